# Sightline on one host: the simulator, two edge cameras, the planner and the robot bridge,
# each in its own container, joined by two Zenoh routers (sightline-probe router):
#
#   network "workstation": router, sim, camera-wrist, camera-external, planner, robot-router
#   network "robot":       robot-router, robot-bridge
#
# `robot-router` stands for the robot PC's side of the link: the bridge only ever talks to
# it, and it reaches the rest through `router`. Disconnecting it from "workstation" is the
# robot PC losing the workstation. Every service is a Zenoh client of a router, by name, with
# multicast scouting off; nothing is published on the host's ports.
#
#   compose/build-images.sh            # once: the images, from `cargo build --release --bins`
#   docker-compose -f compose/docker-compose.yml up -d
#   docker-compose -f compose/docker-compose.yml exec robot-router \
#       sightline-probe observe -c /config/zenoh/observer.json5 -e tcp/127.0.0.1:7447
#
# Variables (all optional): SIGHTLINE_TAG (image tag, latest), SIGHTLINE_PREFIX (key
# prefix, sightline), SIGHTLINE_CASE (the simulated case, s1-1), SIGHTLINE_PLANNER_U
# (the planner's U, all), SIGHTLINE_SCENARIO (the scenario file, ../scenarios/paper.toml),
# SIGHTLINE_ZENOH_CONFIG (the folder of Zenoh files, ./config/zenoh). See compose/README.md.
#
# The ROS 2 path (rmw_zenoh's keys on the same Zenoh network): SIGHTLINE_CAMERA_SOURCE=ros2
# (both cameras read a ROS 2 driver's topics; default sim), SIGHTLINE_BRIDGE_BACKEND=ros2 (the
# bridge drives a ros2_control joint_trajectory_controller; default simulated), ROS_DOMAIN_ID
# (0), the topics SIGHTLINE_{WRIST,EXTERNAL}_{DEPTH,INFO,IMAGE}_TOPIC,
# SIGHTLINE_JOINT_STATES_TOPIC and SIGHTLINE_TRAJECTORY_TOPIC. The profile "ros2-sim" adds the
# simulator's stand-ins for the ROS 2 side (two camera drivers, ros2_control):
#
#   SIGHTLINE_CAMERA_SOURCE=ros2 SIGHTLINE_BRIDGE_BACKEND=ros2 \
#     docker-compose -f compose/docker-compose.yml --profile ros2-sim up -d
version: "2.4"

x-logging: &logging
  driver: json-file
  options:
    max-size: "10m"
    max-file: "3"

x-service: &service
  logging: *logging
  restart: unless-stopped
  read_only: true
  tmpfs:
    - /tmp
  environment:
    RUST_LOG: "info,zenoh=warn"
  networks:
    - workstation

services:
  router:
    <<: *service
    image: sightline/router:${SIGHTLINE_TAG:-latest}
    command: ["router", "-c", "/config/zenoh/router.json5", "-l", "tcp/0.0.0.0:7447"]
    volumes:
      - ${SIGHTLINE_ZENOH_CONFIG:-./config/zenoh}:/config/zenoh:ro
    healthcheck:
      test: ["CMD", "/usr/local/bin/sightline-probe", "health", "-c", "/config/zenoh/health.json5",
             "-m", "client", "-e", "tcp/127.0.0.1:7447", "--timeout-ms", "3000"]
      interval: 10s
      timeout: 5s
      retries: 3
      start_period: 5s

  robot-router:
    <<: *service
    image: sightline/router:${SIGHTLINE_TAG:-latest}
    command: ["router", "-c", "/config/zenoh/robot-router.json5",
              "-l", "tcp/0.0.0.0:7447", "-e", "tcp/router:7447"]
    volumes:
      - ${SIGHTLINE_ZENOH_CONFIG:-./config/zenoh}:/config/zenoh:ro
    networks:
      - workstation
      - robot
    healthcheck:
      test: ["CMD", "/usr/local/bin/sightline-probe", "health", "-c", "/config/zenoh/health.json5",
             "-m", "client", "-e", "tcp/127.0.0.1:7447", "--timeout-ms", "3000"]
      interval: 10s
      timeout: 5s
      retries: 3
      start_period: 5s

  sim:
    <<: *service
    image: sightline/sim:${SIGHTLINE_TAG:-latest}
    command: ["sim-node", "-c", "/config/zenoh/sim.json5", "-m", "client", "-e", "tcp/router:7447",
              "--prefix", "${SIGHTLINE_PREFIX:-sightline}",
              "--scenario", "/config/scenario.toml", "--case", "${SIGHTLINE_CASE:-s1-1}",
              "--duration", "86400", "--start", "planner", "--start-timeout-s", "600",
              "--status-every-s", "10"]
    volumes:
      - ${SIGHTLINE_ZENOH_CONFIG:-./config/zenoh}:/config/zenoh:ro
      - ${SIGHTLINE_SCENARIO:-../scenarios/paper.toml}:/config/scenario.toml:ro
    depends_on: [router]
    healthcheck:
      test: ["CMD", "/usr/local/bin/sightline-probe", "health", "-c", "/config/zenoh/health.json5",
             "-m", "client", "-e", "tcp/router:7447", "--prefix", "${SIGHTLINE_PREFIX:-sightline}",
             "--alive", "simulator/sim", "--timeout-ms", "3000"]
      interval: 15s
      timeout: 5s
      retries: 3
      start_period: 10s

  camera-wrist:
    <<: *service
    image: sightline/edge-camera:${SIGHTLINE_TAG:-latest}
    command: ["-c", "/config/zenoh/camera.json5", "-m", "client", "-e", "tcp/router:7447",
              "--prefix", "${SIGHTLINE_PREFIX:-sightline}",
              "--camera-id", "wrist", "--settings", "/config/camera.toml",
              "--scenario", "/config/scenario.toml",
              "--source", "${SIGHTLINE_CAMERA_SOURCE:-sim}", "--ros-domain", "${ROS_DOMAIN_ID:-0}",
              "--depth-topic", "${SIGHTLINE_WRIST_DEPTH_TOPIC:-/wrist/depth/image_raw}",
              "--info-topic", "${SIGHTLINE_WRIST_INFO_TOPIC:-/wrist/depth/camera_info}",
              "--image-topic", "${SIGHTLINE_WRIST_IMAGE_TOPIC:-/wrist/color/image_raw}"]
    volumes:
      - ${SIGHTLINE_ZENOH_CONFIG:-./config/zenoh}:/config/zenoh:ro
      - ${SIGHTLINE_SCENARIO:-../scenarios/paper.toml}:/config/scenario.toml:ro
      - ./config/camera-wrist.toml:/config/camera.toml:ro
    depends_on: [router]
    healthcheck:
      test: ["CMD", "/usr/local/bin/sightline-probe", "health", "-c", "/config/zenoh/health.json5",
             "-m", "client", "-e", "tcp/router:7447", "--prefix", "${SIGHTLINE_PREFIX:-sightline}",
             "--alive", "camera/wrist", "--timeout-ms", "3000"]
      interval: 15s
      timeout: 5s
      retries: 3
      start_period: 10s

  camera-external:
    <<: *service
    image: sightline/edge-camera:${SIGHTLINE_TAG:-latest}
    command: ["-c", "/config/zenoh/camera.json5", "-m", "client", "-e", "tcp/router:7447",
              "--prefix", "${SIGHTLINE_PREFIX:-sightline}",
              "--camera-id", "external", "--settings", "/config/camera.toml",
              "--scenario", "/config/scenario.toml",
              "--source", "${SIGHTLINE_CAMERA_SOURCE:-sim}", "--ros-domain", "${ROS_DOMAIN_ID:-0}",
              "--depth-topic", "${SIGHTLINE_EXTERNAL_DEPTH_TOPIC:-/external/depth/image_raw}",
              "--info-topic", "${SIGHTLINE_EXTERNAL_INFO_TOPIC:-/external/depth/camera_info}",
              "--image-topic", "${SIGHTLINE_EXTERNAL_IMAGE_TOPIC:-}"]
    volumes:
      - ${SIGHTLINE_ZENOH_CONFIG:-./config/zenoh}:/config/zenoh:ro
      - ${SIGHTLINE_SCENARIO:-../scenarios/paper.toml}:/config/scenario.toml:ro
      - ./config/camera-external.toml:/config/camera.toml:ro
    depends_on: [router]
    healthcheck:
      test: ["CMD", "/usr/local/bin/sightline-probe", "health", "-c", "/config/zenoh/health.json5",
             "-m", "client", "-e", "tcp/router:7447", "--prefix", "${SIGHTLINE_PREFIX:-sightline}",
             "--alive", "camera/external", "--timeout-ms", "3000"]
      interval: 15s
      timeout: 5s
      retries: 3
      start_period: 10s

  planner:
    <<: *service
    image: sightline/planner:${SIGHTLINE_TAG:-latest}
    command: ["-c", "/config/zenoh/planner.json5", "-m", "client", "-e", "tcp/router:7447",
              "--prefix", "${SIGHTLINE_PREFIX:-sightline}",
              "--settings", "/config/planner.toml", "--u", "${SIGHTLINE_PLANNER_U:-all}",
              "--ros-domain", "${ROS_DOMAIN_ID:-0}"]
    volumes:
      - ${SIGHTLINE_ZENOH_CONFIG:-./config/zenoh}:/config/zenoh:ro
      - ./config/planner.toml:/config/planner.toml:ro
      # The reachability map: built at the first start (a minute or two), read afterwards.
      - reach-cache:/var/cache/sightline
    depends_on: [router]
    healthcheck:
      test: ["CMD", "/usr/local/bin/sightline-probe", "health", "-c", "/config/zenoh/health.json5",
             "-m", "client", "-e", "tcp/router:7447", "--prefix", "${SIGHTLINE_PREFIX:-sightline}",
             "--alive", "planner/planner", "--timeout-ms", "3000"]
      interval: 15s
      timeout: 5s
      retries: 3
      # The first start builds the reachability map.
      start_period: 300s

  robot-bridge:
    <<: *service
    image: sightline/robot-bridge:${SIGHTLINE_TAG:-latest}
    command: ["-c", "/config/zenoh/bridge.json5", "-m", "client", "-e", "tcp/robot-router:7447",
              "--prefix", "${SIGHTLINE_PREFIX:-sightline}", "--settings", "/config/bridge.toml",
              "--backend", "${SIGHTLINE_BRIDGE_BACKEND:-simulated}", "--ros-domain", "${ROS_DOMAIN_ID:-0}",
              "--joint-states-topic", "${SIGHTLINE_JOINT_STATES_TOPIC:-/joint_states}",
              "--trajectory-topic", "${SIGHTLINE_TRAJECTORY_TOPIC:-/joint_trajectory_controller/joint_trajectory}"]
    volumes:
      - ${SIGHTLINE_ZENOH_CONFIG:-./config/zenoh}:/config/zenoh:ro
      - ./config/bridge.toml:/config/bridge.toml:ro
    # The bridge is never restarted by the engine: it comes up Stopped and waits for a
    # command planned from the state it measures, but whether an arm that lost its bridge
    # may move again is an operator's call (docker-compose start robot-bridge).
    restart: "no"
    # Time to bring the arm to a controlled stop on SIGTERM.
    stop_grace_period: 10s
    networks:
      - robot
    depends_on: [robot-router]
    healthcheck:
      test: ["CMD", "/usr/local/bin/sightline-probe", "health", "-c", "/config/zenoh/health.json5",
             "-m", "client", "-e", "tcp/robot-router:7447", "--prefix", "${SIGHTLINE_PREFIX:-sightline}",
             "--alive", "bridge/iiwa", "--fresh", "state/iiwa", "--timeout-ms", "3000"]
      interval: 10s
      timeout: 5s
      retries: 3
      start_period: 10s

  # The ROS 2 side, played by the simulator (profile "ros2-sim"; off by default): a depth
  # camera driver per camera, publishing sensor_msgs/Image + CameraInfo (and, for the wrist
  # camera, a mono8 image for marker detection) on the topics above, rendered from the sim
  # node's world and the arm's joint state; and ros2_control on the robot PC's side, a
  # simulated arm that follows the JointTrajectory topic and publishes /joint_states. For a
  # real ROS 2 camera or arm, leave the profile off and join the ROS side's router instead
  # (compose/README.md, "The ROS 2 path").
  ros2-camera-wrist:
    <<: *service
    image: sightline/sim:${SIGHTLINE_TAG:-latest}
    profiles: ["ros2-sim"]
    command: ["ros2", "sim-camera", "-c", "/config/zenoh/sim.json5", "-m", "client",
              "-e", "tcp/router:7447",
              "--prefix", "${SIGHTLINE_PREFIX:-sightline}",
              "--camera-id", "wrist", "--scenario", "/config/scenario.toml",
              "--ros-domain", "${ROS_DOMAIN_ID:-0}",
              "--depth-topic", "${SIGHTLINE_WRIST_DEPTH_TOPIC:-/wrist/depth/image_raw}",
              "--info-topic", "${SIGHTLINE_WRIST_INFO_TOPIC:-/wrist/depth/camera_info}",
              "--image-topic", "${SIGHTLINE_WRIST_IMAGE_TOPIC:-/wrist/color/image_raw}"]
    volumes:
      - ${SIGHTLINE_ZENOH_CONFIG:-./config/zenoh}:/config/zenoh:ro
      - ${SIGHTLINE_SCENARIO:-../scenarios/paper.toml}:/config/scenario.toml:ro
    depends_on: [router]

  ros2-camera-external:
    <<: *service
    image: sightline/sim:${SIGHTLINE_TAG:-latest}
    profiles: ["ros2-sim"]
    command: ["ros2", "sim-camera", "-c", "/config/zenoh/sim.json5", "-m", "client",
              "-e", "tcp/router:7447",
              "--prefix", "${SIGHTLINE_PREFIX:-sightline}",
              "--camera-id", "external", "--scenario", "/config/scenario.toml",
              "--ros-domain", "${ROS_DOMAIN_ID:-0}",
              "--depth-topic", "${SIGHTLINE_EXTERNAL_DEPTH_TOPIC:-/external/depth/image_raw}",
              "--info-topic", "${SIGHTLINE_EXTERNAL_INFO_TOPIC:-/external/depth/camera_info}",
              "--no-image"]
    volumes:
      - ${SIGHTLINE_ZENOH_CONFIG:-./config/zenoh}:/config/zenoh:ro
      - ${SIGHTLINE_SCENARIO:-../scenarios/paper.toml}:/config/scenario.toml:ro
    depends_on: [router]

  ros2-controller:
    <<: *service
    image: sightline/sim:${SIGHTLINE_TAG:-latest}
    profiles: ["ros2-sim"]
    # The arm starts where config/bridge.toml starts the simulated one (the scenario's start).
    command: ["ros2", "sim-controller", "-c", "/config/zenoh/sim.json5", "-m", "client",
              "-e", "tcp/robot-router:7447",
              "--ros-domain", "${ROS_DOMAIN_ID:-0}",
              "--initial-joints", "1.373806,1.689010,-0.221870,1.627967,0.167080,1.470636,0.206565",
              "--joint-states-topic", "${SIGHTLINE_JOINT_STATES_TOPIC:-/joint_states}",
              "--trajectory-topic", "${SIGHTLINE_TRAJECTORY_TOPIC:-/joint_trajectory_controller/joint_trajectory}"]
    volumes:
      - ${SIGHTLINE_ZENOH_CONFIG:-./config/zenoh}:/config/zenoh:ro
    networks:
      - robot
    depends_on: [robot-router]

networks:
  workstation: {}
  robot: {}

volumes:
  reach-cache: {}
