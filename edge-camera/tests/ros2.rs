//! `--source ros2` over real loopback Zenoh sessions: a stand-in ROS 2 camera driver (this
//! test, with `Ros2Node` publishers that attach rmw_zenoh's attachment) feeds depth images
//! and camera info (and a rendered tag image) to the edge camera agent, and Sightline's
//! depth frames and markers come out on Sightline's keys with the driver's size, stamps and
//! depths; bad input is a counted drop by reason, after which good frames still get
//! through; a silent depth topic is reported and the camera publishes again when it returns.

#![allow(clippy::unwrap_used)] // test helpers: a failure is a failed test

use std::sync::atomic::{AtomicU32, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use edge_camera::settings::{Settings, SourceKind};
use edge_camera::source::{MountFile, Ros2Counters};
use edge_camera::{Ros2Feed, RunSummary, build_camera};
use nalgebra::{Isometry3, Vector3};
use sightline_fiducial::{
    CameraIntrinsics, Exposure, RenderOptions, TargetLayout, facing_camera, render_target,
};
use sightline_perception::{DepthImage, PinholeIntrinsics};
use sightline_schemas::{
    CameraInfo, DepthFrame, Keys, MarkerDetections, MarkerFamily, MountKind, WireMessage,
};
use sightline_transport::process::Shutdown;
use sightline_transport::ros2::{Qos, Ros2Node, Ros2Publisher, Ros2Settings};
use sightline_transport::zenoh::Session;
use sightline_transport::{DefaultEndpoints, ZenohArgs, now_ns};
use sightline_wire::ros2::depth::{camera_info_to_ros, depth_to_ros, grey_to_ros};
use sightline_wire::ros2::{encode, msg};
use sightline_wire::{codec_from_wire, intrinsics_from_wire};
use tokio::sync::oneshot;
use tokio::task::JoinHandle;

/// Every wait in these tests: generous, so that a loaded machine does not fail them.
const WAIT: Duration = Duration::from_secs(10);

fn free_endpoint() -> String {
    let listener = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    format!("tcp/127.0.0.1:{}", listener.local_addr().unwrap().port())
}

/// A prefix and a ROS domain of this test's own.
fn unique() -> (String, u32) {
    static N: AtomicU32 = AtomicU32::new(0);
    let n = N.fetch_add(1, Ordering::Relaxed);
    (format!("ros2test{}x{n}", std::process::id()), 20 + n)
}

fn header(stamp_ns: i64) -> msg::Header {
    msg::Header {
        stamp: msg::Time::from_ns(stamp_ns),
        frame_id: "camera_depth_optical_frame".into(),
    }
}

fn intrinsics(width: u32, height: u32) -> PinholeIntrinsics {
    PinholeIntrinsics::from_horizontal_fov(width, height, 70f64.to_radians())
}

fn info(width: u32, height: u32) -> msg::CameraInfo {
    camera_info_to_ros(
        &intrinsics(width, height),
        "plumb_bob",
        &[0.0; 5],
        header(0),
    )
}

/// A depth image of millimetres that vary over the picture (0 = no return in a corner).
fn depth_mm(width: u32, height: u32, base_mm: u16) -> DepthImage {
    let pixels = (0..width * height)
        .map(|i| {
            if i == 0 {
                0
            } else {
                base_mm + (i % width) as u16 + 3 * (i / width) as u16
            }
        })
        .collect();
    DepthImage::new(width, height, 0.001, pixels).unwrap()
}

/// The same depths as a 32FC1 image in metres.
fn metres_image(depth: &DepthImage, stamp_ns: i64) -> msg::Image {
    let data = depth
        .pixels()
        .iter()
        .flat_map(|mm| (f32::from(*mm) * 0.001).to_le_bytes())
        .collect();
    msg::Image {
        header: header(stamp_ns),
        height: depth.height(),
        width: depth.width(),
        encoding: "32FC1".into(),
        is_bigendian: 0,
        step: depth.width() * 4,
        data,
    }
}

/// The paper's target: a 0.08 m cube with a 0.064 m tag (ids 0–5) on each face.
fn cube() -> TargetLayout {
    TargetLayout::cube(0.08, 0.064, [0, 1, 2, 3, 4, 5]).unwrap()
}

/// [`cube`] as a layout file, written once for the whole test binary.
fn cube_layout_file() -> std::path::PathBuf {
    static WRITTEN: std::sync::OnceLock<std::path::PathBuf> = std::sync::OnceLock::new();
    WRITTEN
        .get_or_init(|| {
            let path =
                std::env::temp_dir().join(format!("edge-camera-ros2-{}.toml", std::process::id()));
            std::fs::write(&path, toml::to_string(&cube()).unwrap()).unwrap();
            path
        })
        .clone()
}

type Received = Arc<Mutex<Vec<(Vec<u8>, Instant)>>>;

/// The stand-in driver, the edge camera agent it feeds, and what comes out on Sightline's
/// keys.
struct Rig {
    session: Session,
    _node: Ros2Node,
    depth: Ros2Publisher<msg::Image>,
    info: Ros2Publisher<msg::CameraInfo>,
    image: Ros2Publisher<msg::Image>,
    frames: Received,
    markers: Received,
    feed: Ros2Feed,
    keys: Keys,
    camera_id: String,
    stop: Option<oneshot::Sender<()>>,
    agent: JoinHandle<RunSummary>,
}

fn collect(into: &Received) -> impl Fn(sightline_transport::zenoh::sample::Sample) + use<> {
    let into = Arc::clone(into);
    move |sample| {
        let bytes = sample.payload().to_bytes().to_vec();
        into.lock().unwrap().push((bytes, Instant::now()));
    }
}

impl Rig {
    /// A camera `camera_id` taking `/<id>/depth/image_raw`, `/<id>/depth/camera_info` and
    /// (with `image`) `/<id>/color/image_raw`, fixed in the world 1 m up.
    async fn start(camera_id: &str, configure: impl FnOnce(&mut Settings)) -> Rig {
        let (prefix, domain) = unique();
        let mut settings = Settings {
            camera_id: camera_id.into(),
            prefix,
            status_every_s: 0.0,
            ..Settings::default()
        };
        settings.source.kind = SourceKind::Ros2;
        settings.source.ros2.domain = domain;
        settings.source.ros2.mount = Some(MountFile::World {
            translation_m: [0.0, 0.0, 1.0],
            rotation_xyzw: [0.0, 0.0, 0.0, 1.0],
        });
        configure(&mut settings);
        settings.validate().unwrap();
        let camera = build_camera(&settings, std::path::Path::new(".")).unwrap();
        let feed = camera.feed().cloned().expect("a ROS 2 camera has a feed");

        let endpoint = free_endpoint();
        let (hub, spoke) = ZenohArgs::hub_and_spoke(&endpoint);
        let session = tokio::time::timeout(WAIT, hub.open(&DefaultEndpoints::default()))
            .await
            .unwrap()
            .unwrap();
        let keys = settings.keys().unwrap();
        let frames: Received = Arc::default();
        let markers: Received = Arc::default();
        for (key, into) in [
            (keys.camera_depth(camera_id).unwrap(), &frames),
            (keys.camera_markers(camera_id).unwrap(), &markers),
        ] {
            // Subscriptions live as long as the session (background).
            session
                .declare_subscriber(key)
                .callback(collect(into))
                .background()
                .await
                .unwrap();
        }
        let ros2 = Ros2Settings {
            domain,
            ..Ros2Settings::default()
        };
        let node = Ros2Node::new(&session, &ros2, "stand_in_camera")
            .await
            .unwrap();
        let depth = node
            .publisher::<msg::Image>(&format!("/{camera_id}/depth/image_raw"), Qos::SENSOR_DATA)
            .await
            .unwrap();
        let info = node
            .publisher::<msg::CameraInfo>(
                &format!("/{camera_id}/depth/camera_info"),
                Qos::SENSOR_DATA,
            )
            .await
            .unwrap();
        let image = node
            .publisher::<msg::Image>(&format!("/{camera_id}/color/image_raw"), Qos::SENSOR_DATA)
            .await
            .unwrap();

        let (stop, stopped) = oneshot::channel::<()>();
        let agent = tokio::spawn(async move {
            edge_camera::run(&settings, camera, &spoke, async {
                let _ = stopped.await;
                Shutdown::Interrupt
            })
            .await
            .unwrap()
        });
        Rig {
            session,
            _node: node,
            depth,
            info,
            image,
            frames,
            markers,
            feed,
            keys,
            camera_id: camera_id.into(),
            stop: Some(stop),
            agent,
        }
    }

    /// Publishes the camera info and `depth` (and `image` first, when given) until a
    /// Sightline frame stamped `stamp_ns` arrives (a retry period while the routes form,
    /// not a bound); returns that frame and when it arrived.
    async fn frame_through(
        &self,
        stamp_ns: i64,
        info: &msg::CameraInfo,
        depth: &msg::Image,
        image: Option<&msg::Image>,
    ) -> (DepthFrame, Instant) {
        let deadline = Instant::now() + WAIT;
        loop {
            self.info.publish(info).await.unwrap();
            if let Some(image) = image {
                self.image.publish(image).await.unwrap();
            }
            self.depth.publish(depth).await.unwrap();
            let poll_until = Instant::now() + Duration::from_millis(150);
            while Instant::now() < poll_until {
                if let Some(found) = self.frame_stamped(stamp_ns) {
                    return found;
                }
                tokio::time::sleep(Duration::from_millis(5)).await;
            }
            assert!(
                Instant::now() < deadline,
                "no Sightline frame stamped {stamp_ns} within {WAIT:?}; ROS 2: {}",
                self.feed.counters()
            );
        }
    }

    fn frame_stamped(&self, stamp_ns: i64) -> Option<(DepthFrame, Instant)> {
        self.frames.lock().unwrap().iter().find_map(|(bytes, at)| {
            let frame = DepthFrame::decode(bytes).unwrap();
            (frame.header.stamp_ns == stamp_ns).then_some((frame, *at))
        })
    }

    /// Waits for markers stamped `stamp_ns`.
    async fn markers_stamped(&self, stamp_ns: i64) -> MarkerDetections {
        let deadline = Instant::now() + WAIT;
        loop {
            let found = self.markers.lock().unwrap().iter().find_map(|(bytes, _)| {
                let m = MarkerDetections::decode(bytes).unwrap();
                (m.header.stamp_ns == stamp_ns).then_some(m)
            });
            if let Some(m) = found {
                return m;
            }
            assert!(
                Instant::now() < deadline,
                "no markers stamped {stamp_ns} within {WAIT:?}; ROS 2: {}",
                self.feed.counters()
            );
            tokio::time::sleep(Duration::from_millis(10)).await;
        }
    }

    /// Waits until the feed's counters satisfy `done`.
    async fn counted(&self, what: &str, done: impl Fn(&Ros2Counters) -> bool) {
        let deadline = Instant::now() + WAIT;
        while !done(&self.feed.counters()) {
            assert!(
                Instant::now() < deadline,
                "{what}: not counted within {WAIT:?}: {}",
                self.feed.counters()
            );
            tokio::time::sleep(Duration::from_millis(10)).await;
        }
    }

    async fn stop(mut self) -> RunSummary {
        if let Some(stop) = self.stop.take() {
            let _ = stop.send(());
        }
        let summary = tokio::time::timeout(WAIT, self.agent)
            .await
            .expect("the agent stops")
            .unwrap();
        self.session.close().await.unwrap();
        summary
    }
}

fn decoded_pixels(frame: &DepthFrame) -> Vec<u16> {
    let k = intrinsics_from_wire(&frame.intrinsics);
    sightline_perception::decode(
        codec_from_wire(frame.codec),
        &frame.payload,
        k.pixel_count(),
    )
    .unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_drivers_depth_images_come_out_as_sightline_frames_with_their_stamps() {
    let rig = Rig::start("rgbd", |_| {}).await;
    let camera_info = info(64, 48);
    let depth = depth_mm(64, 48, 700);
    let t1 = now_ns();
    let (frame, _) = rig
        .frame_through(t1, &camera_info, &depth_to_ros(&depth, header(t1)), None)
        .await;
    assert_eq!(frame.camera_id, "rgbd");
    assert_eq!(frame.header.frame_id, "rgbd_optical_frame");
    assert_eq!(intrinsics_from_wire(&frame.intrinsics), intrinsics(64, 48));
    assert!((frame.depth_scale_m - 0.001).abs() < 1e-12);
    assert!((frame.min_range_m - 0.25).abs() < 1e-6 && (frame.max_range_m - 6.0).abs() < 1e-6);
    assert_eq!(decoded_pixels(&frame), depth.pixels(), "16UC1 millimetres");

    // 32FC1 metres: the same depths, to the millimetre.
    let t2 = t1 + 33_000_000;
    let (frame, _) = rig
        .frame_through(t2, &camera_info, &metres_image(&depth, t2), None)
        .await;
    assert_eq!(decoded_pixels(&frame), depth.pixels(), "32FC1 metres");

    // The camera's CameraInfo: the driver's intrinsics, the configured mount.
    let replies = rig
        .session
        .get(rig.keys.camera_info(&rig.camera_id).unwrap())
        .timeout(WAIT)
        .await
        .unwrap();
    let reply = tokio::time::timeout(WAIT, replies.recv_async())
        .await
        .unwrap()
        .unwrap();
    let sightline_info = CameraInfo::decode(&reply.result().unwrap().payload().to_bytes()).unwrap();
    assert_eq!(sightline_info.camera_id, "rgbd");
    assert_eq!(
        intrinsics_from_wire(&sightline_info.intrinsics),
        intrinsics(64, 48)
    );
    assert_eq!(sightline_info.distortion_model, "plumb_bob");
    assert_eq!(sightline_info.mount.kind, MountKind::World);
    assert!((sightline_info.mount.parent_from_camera.translation.z - 1.0).abs() < 1e-12);

    // 640×480 at 30 Hz: how long from the driver's publication to Sightline's frame.
    let camera_info = info(640, 480);
    let depth = depth_mm(640, 480, 900);
    let t3 = t2 + 33_000_000;
    rig.frame_through(t3, &camera_info, &depth_to_ros(&depth, header(t3)), None)
        .await;
    let mut latencies_ms = Vec::new();
    for i in 1..=30 {
        let stamp = t3 + i * 33_000_000;
        let image = depth_to_ros(&depth, header(stamp));
        rig.info.publish(&camera_info).await.unwrap();
        let sent = Instant::now();
        rig.depth.publish(&image).await.unwrap();
        // Best effort, dropped on congestion: a frame not here within this window is lost.
        let window = sent + Duration::from_secs(1);
        while Instant::now() < window {
            if let Some((_, at)) = rig.frame_stamped(stamp) {
                latencies_ms.push((at - sent).as_secs_f64() * 1e3);
                break;
            }
            tokio::time::sleep(Duration::from_millis(1)).await;
        }
        tokio::time::sleep(Duration::from_millis(33)).await;
    }
    assert!(
        latencies_ms.len() >= 15,
        "only {} of 30 frames came through; {}",
        latencies_ms.len(),
        rig.feed.counters()
    );
    latencies_ms.sort_by(f64::total_cmp);
    eprintln!(
        "640x480 16UC1 -> Sightline DepthFrame (rvl), driver publication to arrival: median \
         {:.1} ms, max {:.1} ms ({} of 30 frames came through)",
        latencies_ms[latencies_ms.len() / 2],
        latencies_ms[latencies_ms.len() - 1],
        latencies_ms.len()
    );
    let summary = rig.stop().await;
    let ros2 = summary.ros2.expect("a ROS 2 camera's counters");
    assert_eq!(ros2.dropped(), 0, "{ros2}");
    assert!(summary.camera.frames >= 18, "{summary}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn markers_read_in_a_rendered_tag_image_come_out_with_the_targets_pose() {
    let layout_path = cube_layout_file();
    let layout = cube();
    let rig = Rig::start("tagcam", |s| {
        s.source.ros2.image_topic = "/tagcam/color/image_raw".into();
        s.source.ros2.target_layout = layout_path;
    })
    .await;

    let k = intrinsics(640, 480);
    let camera = CameraIntrinsics::new(k.fx, k.fy, k.cx, k.cy, 640, 480).unwrap();
    // 0.6 m ahead, a little off-axis, turned: two faces in view.
    let truth = facing_camera(&Vector3::new(0.05, -0.03, 0.6), 0.5, 0.8, 0.3);
    let grey = render_target(
        &camera,
        &layout,
        &Exposure::still(truth),
        &RenderOptions::clean(),
    )
    .unwrap();
    let depth = depth_mm(640, 480, 600);
    let camera_info = info(640, 480);
    let t1 = now_ns();
    let image = grey_to_ros(640, 480, grey.pixels().to_vec(), header(t1));
    rig.frame_through(
        t1,
        &camera_info,
        &depth_to_ros(&depth, header(t1)),
        Some(&image),
    )
    .await;
    let found = rig.markers_stamped(t1).await;
    assert_eq!(found.camera_id, "tagcam");
    let pose: Isometry3<f64> = found.camera_from_target.expect("the target is found");
    let error_m = (pose.translation.vector - truth.translation.vector).norm();
    assert!(error_m < 0.01, "{error_m} m off at 0.6 m");
    assert!(pose.rotation.angle_to(&truth.rotation) < 3f64.to_radians());
    assert!(!found.markers.is_empty());
    for marker in &found.markers {
        assert!(marker.id < 6, "{}", marker.id);
        assert_eq!(marker.family, MarkerFamily::AprilTag36h11);
        assert!(marker.reprojection_error_px < 1.0, "{marker:?}");
        assert!(
            marker
                .corners_px
                .iter()
                .flatten()
                .all(|v| (0.0..640.0).contains(v))
        );
    }
    assert!(found.detect_us > 0.0);
    let first_detect_us = found.detect_us;

    // The same picture in colour (rgb8), read at a later instant: stamped with it.
    let t2 = t1 + 50_000_000;
    let rgb: Vec<u8> = grey.pixels().iter().flat_map(|g| [*g, *g, *g]).collect();
    let colour = msg::Image {
        header: header(t2),
        height: 480,
        width: 640,
        encoding: "rgb8".into(),
        is_bigendian: 0,
        step: 640 * 3,
        data: rgb,
    };
    rig.frame_through(
        t2,
        &camera_info,
        &depth_to_ros(&depth, header(t2)),
        Some(&colour),
    )
    .await;
    let found = rig.markers_stamped(t2).await;
    eprintln!(
        "640x480 AprilTag detection and fusion on the ROS 2 path: {:.1} ms (the first, which \
         builds the detector: {:.1} ms)",
        found.detect_us * 1e-3,
        first_detect_us * 1e-3
    );
    let pose = found.camera_from_target.expect("found in colour too");
    assert!((pose.translation.vector - truth.translation.vector).norm() < 0.01);

    // An empty picture: the target is reported not found.
    let t3 = t2 + 50_000_000;
    let blank = grey_to_ros(640, 480, vec![128; 640 * 480], header(t3));
    rig.frame_through(
        t3,
        &camera_info,
        &depth_to_ros(&depth, header(t3)),
        Some(&blank),
    )
    .await;
    let missed = rig.markers_stamped(t3).await;
    assert!(missed.camera_from_target.is_none() && missed.markers.is_empty());
    let summary = rig.stop().await;
    assert!(summary.camera.target_found >= 2, "{summary}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bad_ros2_input_is_counted_by_reason_and_good_frames_still_get_through() {
    let layout = cube_layout_file();
    let rig = Rig::start("badcam", |s| {
        s.source.ros2.image_topic = "/badcam/color/image_raw".into();
        s.source.ros2.target_layout = layout;
    })
    .await;
    let camera_info = info(32, 24);
    let depth = depth_mm(32, 24, 500);
    let t0 = now_ns();
    rig.frame_through(t0, &camera_info, &depth_to_ros(&depth, header(t0)), None)
        .await;
    let good = depth_to_ros(&depth, header(t0 + 1));

    // Wrong encoding on the depth topic, and a depth encoding on the image topic.
    let mut colour = good.clone();
    colour.encoding = "rgb8".into();
    colour.step = 32 * 3;
    colour.data = vec![0; 32 * 3 * 24];
    rig.depth.publish(&colour).await.unwrap();
    rig.counted("depth in rgb8", |c| c.bad_encoding == 1).await;
    rig.image.publish(&good).await.unwrap();
    rig.counted("16UC1 on the image topic", |c| c.bad_encoding == 2)
        .await;
    // Data shorter than step × height; a step shorter than a row; a forged huge size.
    let mut short = good.clone();
    short.data.truncate(100);
    rig.depth.publish(&short).await.unwrap();
    let mut narrow = good.clone();
    narrow.step = 10;
    rig.depth.publish(&narrow).await.unwrap();
    let huge = msg::Image {
        width: 5000,
        height: 5000,
        step: 10_000,
        ..good.clone()
    };
    rig.depth.publish(&huge).await.unwrap();
    rig.counted("bad sizes", |c| c.bad_size == 3).await;
    // A well-formed image that is not the camera info's size.
    let small = depth_to_ros(&depth_mm(16, 12, 500), header(t0 + 2));
    rig.depth.publish(&small).await.unwrap();
    rig.counted("16x12 against 32x24", |c| c.size_mismatch == 1)
        .await;
    // Truncated CDR, and a sample without rmw_zenoh's attachment.
    let bytes = encode(&good);
    rig.depth
        .put(bytes[..bytes.len() / 2].to_vec())
        .await
        .unwrap();
    rig.info.put(vec![0u8, 1, 0, 0, 7]).await.unwrap();
    rig.counted("truncated CDR", |c| c.bad_payload == 2).await;
    rig.session
        .put(rig.depth.key().to_owned(), bytes.clone())
        .await
        .unwrap();
    rig.counted("no attachment", |c| c.bad_attachment == 1)
        .await;
    // A camera info whose K is not a camera; and one with a NaN distortion.
    let mut nan = camera_info.clone();
    nan.k[0] = f64::NAN;
    rig.info.publish(&nan).await.unwrap();
    let mut distorted = camera_info.clone();
    distorted.d[1] = f64::INFINITY;
    rig.info.publish(&distorted).await.unwrap();
    rig.counted("bad camera infos", |c| c.bad_camera_info == 2)
        .await;

    // The camera still runs: the next good frame goes out, with the intrinsics kept.
    let t1 = t0 + 100_000_000;
    let (frame, _) = rig
        .frame_through(t1, &camera_info, &depth_to_ros(&depth, header(t1)), None)
        .await;
    assert_eq!(decoded_pixels(&frame), depth.pixels());
    assert_eq!(intrinsics_from_wire(&frame.intrinsics), intrinsics(32, 24));
    let summary = rig.stop().await;
    let c = summary.ros2.unwrap();
    assert_eq!(
        (
            c.bad_encoding,
            c.bad_size,
            c.size_mismatch,
            c.bad_payload,
            c.bad_attachment,
            c.bad_camera_info,
            c.detector_failed
        ),
        (2, 3, 1, 2, 1, 2, 0),
        "{c}"
    );
    assert_eq!(c.dropped(), 11);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_silent_depth_topic_is_reported_and_the_camera_publishes_again_when_it_returns() {
    let rig = Rig::start("quiet", |s| s.source.ros2.silent_after_ms = 200).await;
    let camera_info = info(32, 24);
    let depth = depth_mm(32, 24, 1500);
    let t0 = now_ns();
    rig.frame_through(t0, &camera_info, &depth_to_ros(&depth, header(t0)), None)
        .await;
    // The driver stops for three silence periods (the condition, not a measurement).
    tokio::time::sleep(Duration::from_millis(600)).await;
    let t1 = now_ns();
    rig.frame_through(t1, &camera_info, &depth_to_ros(&depth, header(t1)), None)
        .await;
    let summary = rig.stop().await;
    assert!(summary.camera.frames >= 2, "{summary}");
    assert!(
        summary.camera.skipped >= 1,
        "the silence is a skipped tick: {summary}"
    );
    assert_eq!(summary.ros2.unwrap().dropped(), 0);
}

/// Built with the simulator, a ROS 2 camera standing in for a scenario camera takes its
/// mount, its range and its target from the scenario.
#[cfg(feature = "sim")]
#[test]
fn a_ros2_camera_takes_what_its_settings_leave_out_from_the_scenario_camera() {
    let mut s = Settings {
        camera_id: "wrist".into(),
        ..Settings::default()
    };
    s.source.kind = SourceKind::Ros2;
    s.source.ros2.image_topic = "/wrist/color/image_raw".into();
    let camera = build_camera(&s, std::path::Path::new(".")).unwrap();
    let d = camera.description();
    assert!(
        matches!(&d.mount, sightline_robot::CameraMount::RobotLink { link, .. } if link == "camera_optical_frame"),
        "{:?}",
        d.mount
    );
    assert!((d.range.min_m - 0.25).abs() < 1e-12 && (d.range.max_m - 6.0).abs() < 1e-12);
    // A camera the scenario does not have must say where it is.
    s.camera_id = "d435".into();
    let error = build_camera(&s, std::path::Path::new("."))
        .unwrap_err()
        .to_string();
    assert!(error.contains("d435"), "{error}");
    s.source.ros2.mount = Some(MountFile::World {
        translation_m: [0.0; 3],
        rotation_xyzw: [0.0, 0.0, 0.0, 1.0],
    });
    build_camera(&s, std::path::Path::new(".")).unwrap();
}

/// The ROS 2 path reads the target as the simulated camera does: the stand-in driver's
/// picture (the simulated camera's rendered intensity image of a world, with its depth and
/// intrinsics) fed to a ROS 2 camera standing in for the same scenario camera gives the
/// very markers and target pose the simulated camera's rendered detection gives.
#[cfg(feature = "sim")]
#[test]
fn the_ros2_path_reads_the_same_markers_as_the_simulated_camera_in_the_same_picture() {
    use edge_camera::inputs::{Inputs, SharedInputs};
    use edge_camera::settings::MarkerMode;
    use edge_camera::{FrameSource, SimSource};
    use sightline_schemas::{Header, JointState};
    use sightline_sim::{Case, DetectionMode, ScenarioFile, SimOptions, Simulation};
    use sightline_transport::ros2::{Attachment, Received, SampleError};
    use sightline_wire::WORLD_FRAME;
    use sightline_wire::sim::world_state_from_world;

    const T0_NS: i64 = 1_700_000_000_000_000_000;
    fn received<T>(message: T) -> Result<Received<T>, SampleError> {
        Ok(Received {
            message,
            attachment: Attachment {
                sequence_number: 1,
                source_timestamp_ns: T0_NS,
                source_gid: [0; 16],
            },
            received_ns: T0_NS,
        })
    }
    let file = ScenarioFile::paper();
    let options = SimOptions {
        detection: DetectionMode::Rendered,
        ..SimOptions::default()
    };
    let sim = Simulation::new(&file, Case::Scenario2Stop, 3, options).unwrap();
    let mut native = Settings {
        camera_id: "wrist".into(),
        ..Settings::default()
    };
    native.source.sim.markers = MarkerMode::Rendered;
    let mut simulated = SimSource::new(&file, std::path::Path::new("."), &native).unwrap();
    let mut inputs = Inputs::new(simulated.joint_names().unwrap().to_vec());
    let world = world_state_from_world(
        sim.world(),
        Header::new(T0_NS, 0, WORLD_FRAME),
        &sim.case().name(),
        sim.seed(),
        0,
    );
    inputs.on_world_state(&world.encode(), T0_NS).unwrap();
    let joints = JointState::at_rest(
        Header::new(T0_NS, 0, "iiwa_link_0"),
        "iiwa",
        sim.model().dof_names(),
        sim.joint_positions().to_vec(),
    );
    inputs.on_joint_state(&joints.encode(), T0_NS).unwrap();
    let inputs = SharedInputs::new(inputs);
    let capture = simulated.capture(&inputs, T0_NS).unwrap();
    let stamp = header(capture.stamp_ns);
    let depth = depth_to_ros(capture.image, stamp.clone());
    let expected_pixels = capture.image.pixels().to_vec();
    let expected = capture.markers.expect("the simulated wrist camera detects");
    assert!(
        expected.camera_from_target.is_some(),
        "the start pose sees the target"
    );
    let k = simulated.description().intrinsics;
    let grey = simulated
        .intensity_image()
        .expect("rendered markers make an image");
    let image = grey_to_ros(
        grey.width(),
        grey.height(),
        grey.pixels().to_vec(),
        stamp.clone(),
    );

    let mut s = Settings {
        camera_id: "wrist".into(),
        ..Settings::default()
    };
    s.source.kind = SourceKind::Ros2;
    s.source.ros2.image_topic = "/wrist/color/image_raw".into();
    let mut camera = build_camera(&s, std::path::Path::new(".")).unwrap();
    let feed = camera.feed().unwrap().clone();
    feed.on_camera_info(received(camera_info_to_ros(&k, "", &[], stamp)));
    feed.on_image(received(image));
    feed.on_depth(received(depth));
    let out = camera.tick(&inputs, T0_NS).unwrap();
    let markers = MarkerDetections::decode(&out.markers.expect("markers read")).unwrap();
    assert_eq!(markers.camera_from_target, expected.camera_from_target);
    assert_eq!(markers.markers, expected.markers);
    assert_eq!(markers.header.stamp_ns, T0_NS);
    let frame = DepthFrame::decode(&out.depth).unwrap();
    assert_eq!(decoded_pixels(&frame), expected_pixels);
}
