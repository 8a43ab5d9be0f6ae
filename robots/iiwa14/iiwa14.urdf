<?xml version="1.0"?>
<!--
  KUKA LBR iiwa 14 R820 with a flange-mounted RGB-D camera, written for Sightline from the
  published kinematic data (see README.md beside this file). Link frames sit on the joint
  axes and are all aligned with the base at q = 0 (the arm then points straight up).
  Collision geometry is capsules (URDF 1.2 <capsule>, read by urdf-rs) that bound the links;
  no meshes are shipped.
-->
<robot name="iiwa14">
  <link name="iiwa_link_0">
    <visual>
      <origin xyz="-0.02 0 0.09" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.09" length="0.04"/></geometry>
    </visual>
    <collision>
      <origin xyz="-0.02 0 0.09" rpy="0 1.5707963267948966 0"/>
      <geometry><capsule radius="0.09" length="0.04"/></geometry>
    </collision>
  </link>
  <link name="iiwa_link_1">
    <visual>
      <origin xyz="0 0 0.13125" rpy="0 0 0"/>
      <geometry><cylinder radius="0.09" length="0.1425"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 0.13125" rpy="0 0 0"/>
      <geometry><capsule radius="0.09" length="0.1425"/></geometry>
    </collision>
  </link>
  <joint name="iiwa_joint_1" type="revolute">
    <parent link="iiwa_link_0"/>
    <child link="iiwa_link_1"/>
    <origin xyz="0 0 0.1575" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <!-- ±170°, 85°/s -->
    <limit lower="-2.9670597284" upper="2.9670597284" velocity="1.4835298642" effort="320"/>
  </joint>
  <link name="iiwa_link_2">
    <visual>
      <origin xyz="0 0 0.085" rpy="0 0 0"/>
      <geometry><cylinder radius="0.09" length="0.17"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 0.085" rpy="0 0 0"/>
      <geometry><capsule radius="0.09" length="0.17"/></geometry>
    </collision>
  </link>
  <joint name="iiwa_joint_2" type="revolute">
    <parent link="iiwa_link_1"/>
    <child link="iiwa_link_2"/>
    <origin xyz="0 0 0.2025" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <!-- ±120°, 85°/s -->
    <limit lower="-2.0943951024" upper="2.0943951024" velocity="1.4835298642" effort="320"/>
  </joint>
  <link name="iiwa_link_3">
    <visual>
      <origin xyz="0 0 0.12275" rpy="0 0 0"/>
      <geometry><cylinder radius="0.08" length="0.1855"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 0.12275" rpy="0 0 0"/>
      <geometry><capsule radius="0.08" length="0.1855"/></geometry>
    </collision>
  </link>
  <joint name="iiwa_joint_3" type="revolute">
    <parent link="iiwa_link_2"/>
    <child link="iiwa_link_3"/>
    <origin xyz="0 0 0.2045" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <!-- ±170°, 100°/s -->
    <limit lower="-2.9670597284" upper="2.9670597284" velocity="1.7453292520" effort="176"/>
  </joint>
  <link name="iiwa_link_4">
    <visual>
      <origin xyz="0 0 0.085" rpy="0 0 0"/>
      <geometry><cylinder radius="0.08" length="0.17"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 0.085" rpy="0 0 0"/>
      <geometry><capsule radius="0.08" length="0.17"/></geometry>
    </collision>
  </link>
  <joint name="iiwa_joint_4" type="revolute">
    <parent link="iiwa_link_3"/>
    <child link="iiwa_link_4"/>
    <origin xyz="0 0 0.2155" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <!-- ±120°, 75°/s -->
    <limit lower="-2.0943951024" upper="2.0943951024" velocity="1.3089969390" effort="176"/>
  </joint>
  <link name="iiwa_link_5">
    <visual>
      <origin xyz="0 0 0.12275" rpy="0 0 0"/>
      <geometry><cylinder radius="0.075" length="0.1855"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 0.12275" rpy="0 0 0"/>
      <geometry><capsule radius="0.075" length="0.1855"/></geometry>
    </collision>
  </link>
  <joint name="iiwa_joint_5" type="revolute">
    <parent link="iiwa_link_4"/>
    <child link="iiwa_link_5"/>
    <origin xyz="0 0 0.1845" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <!-- ±170°, 130°/s -->
    <limit lower="-2.9670597284" upper="2.9670597284" velocity="2.2689280276" effort="110"/>
  </joint>
  <link name="iiwa_link_6">
    <visual>
      <origin xyz="0 0 0.03" rpy="0 0 0"/>
      <geometry><cylinder radius="0.075" length="0.06"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 0.03" rpy="0 0 0"/>
      <geometry><capsule radius="0.075" length="0.06"/></geometry>
    </collision>
  </link>
  <joint name="iiwa_joint_6" type="revolute">
    <parent link="iiwa_link_5"/>
    <child link="iiwa_link_6"/>
    <origin xyz="0 0 0.2155" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <!-- ±120°, 135°/s -->
    <limit lower="-2.0943951024" upper="2.0943951024" velocity="2.3561944902" effort="40"/>
  </joint>
  <link name="iiwa_link_7">
    <visual>
      <origin xyz="0 0 -0.01" rpy="0 0 0"/>
      <geometry><cylinder radius="0.055" length="0.02"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 -0.01" rpy="0 0 0"/>
      <geometry><capsule radius="0.055" length="0.02"/></geometry>
    </collision>
  </link>
  <joint name="iiwa_joint_7" type="revolute">
    <parent link="iiwa_link_6"/>
    <child link="iiwa_link_7"/>
    <origin xyz="0 0 0.081" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <!-- ±175°, 135°/s -->
    <limit lower="-3.0543261910" upper="3.0543261910" velocity="2.3561944902" effort="40"/>
  </joint>
  <!-- The flange (media flange face): 0.126 m past the wrist centre, z out of the flange. -->
  <link name="iiwa_link_ee"/>
  <joint name="iiwa_joint_ee" type="fixed">
    <parent link="iiwa_link_7"/>
    <child link="iiwa_link_ee"/>
    <origin xyz="0 0 0.045" rpy="0 0 0"/>
  </joint>
  <!-- Camera body (RealSense-sized, 90 x 25 x 25 mm) on the flange face, ROS body frame:
       x forward (= flange z), y left, z up. -->
  <link name="camera_link">
    <visual>
      <geometry><box size="0.025 0.09 0.025"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
      <geometry><capsule radius="0.018" length="0.09"/></geometry>
    </collision>
  </link>
  <joint name="camera_mount_joint" type="fixed">
    <parent link="iiwa_link_ee"/>
    <child link="camera_link"/>
    <origin xyz="0 0 0.0125" rpy="0 -1.5707963267948966 0"/>
  </joint>
  <!-- Optical frame at the front face: z forward (along the flange z), x right, y down. -->
  <link name="camera_optical_frame"/>
  <joint name="camera_optical_joint" type="fixed">
    <parent link="camera_link"/>
    <child link="camera_optical_frame"/>
    <origin xyz="0.0125 0 0" rpy="-1.5707963267948966 0 -1.5707963267948966"/>
  </joint>
</robot>
