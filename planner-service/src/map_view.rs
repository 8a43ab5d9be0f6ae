//! The map for viewers and recorders: the occupied voxels of the planner's map as an
//! `OccupancyMap` on `<prefix>/planner/<planner_id>/map`, at most `[view] map_rate_hz`
//! messages a second and `[view] map_max_voxels` voxels a message (the nearest to the arm's
//! base kept; `sightline_wire::occupancy_map_to_wire` says how).
//!
//! The control thread never builds the message: after a step that finds one due, it copies
//! the distance field's dense occupancy (a byte a voxel, into a reused buffer: about 10 µs
//! for the shipped 5 cm box, 0.2 ms at 2 cm; `cargo bench -p sightline-wire --bench
//! occupancy_map`) and hands the copy to a thread of its own, which makes the message
//! (0.2 ms at 5 cm, a few at 2 cm), encodes and publishes it, and hands the buffer back. While
//! that thread is still busy with one map, a due map is skipped (counted), not queued.

use std::sync::mpsc::{self, Receiver, SyncSender, TrySendError};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use nalgebra::Point3;
use sightline_planner::Planner;
use sightline_schemas::{Header, WireMessage};
use sightline_transport::process::PerKind;
use sightline_transport::zenoh::Wait;
use sightline_transport::zenoh::pubsub::Publisher;
use sightline_wire::{OccupancySnapshot, WORLD_FRAME};
use tracing::warn;

use crate::settings::ViewSettings;

/// One map for the thread: the snapshot, and the header it goes out with.
struct Job {
    snapshot: OccupancySnapshot,
    stamp_ns: i64,
    seq: u64,
}

/// What the map view did, for the log at the end.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct MapViewCounts {
    /// Maps published.
    pub sent: u64,
    /// Maps due while the thread was still busy with the one before.
    pub skipped: u64,
    /// Maps that could not be made or published.
    pub failed: u64,
}

impl std::fmt::Display for MapViewCounts {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} maps sent, {} skipped (the map thread still busy), {} failed",
            self.sent, self.skipped, self.failed
        )
    }
}

/// The control thread's side of the map view.
pub struct MapView {
    period: Duration,
    next_due: Instant,
    seq: u64,
    to_thread: Option<SyncSender<Job>>,
    returned: Receiver<OccupancySnapshot>,
    /// A buffer to copy the next map into.
    idle: Option<OccupancySnapshot>,
    /// Maps handed to the thread whose buffer has not come back.
    in_flight: usize,
    skipped: u64,
    failed: u64,
    warn: PerKind,
    thread: Option<JoinHandle<MapViewCounts>>,
}

impl MapView {
    /// Starts the map thread publishing on `publisher`; `None` when `[view]` turns maps off.
    pub fn start(
        publisher: Publisher<'static>,
        settings: &ViewSettings,
        planner_id: &str,
        keep_nearest_to: Point3<f64>,
        now: Instant,
    ) -> std::io::Result<Option<Self>> {
        let Some(period) = settings.map_period() else {
            return Ok(None);
        };
        let (to_thread, jobs) = mpsc::sync_channel::<Job>(1);
        let (give_back, returned) = mpsc::channel();
        let planner_id = planner_id.to_owned();
        let max_voxels = settings.map_max_voxels;
        let thread = std::thread::Builder::new()
            .name("map-view".into())
            .spawn(move || {
                publish_maps(
                    &publisher,
                    &jobs,
                    &give_back,
                    &planner_id,
                    max_voxels,
                    &keep_nearest_to,
                )
            })?;
        Ok(Some(Self {
            period,
            next_due: now,
            seq: 0,
            to_thread: Some(to_thread),
            returned,
            idle: None,
            in_flight: 0,
            skipped: 0,
            failed: 0,
            warn: PerKind::new(Duration::from_secs(5)),
            thread: Some(thread),
        }))
    }

    /// Called by the control loop after each step: when a map is due, copies the
    /// planner's distance field's occupancy (its map at the last fusion) and hands it to
    /// the thread. Never blocks.
    pub fn after_step(&mut self, planner: &Planner, now: Instant, stamp_ns: i64) {
        if now < self.next_due {
            return;
        }
        self.next_due += self.period;
        if self.next_due <= now {
            self.next_due = now + self.period;
        }
        while let Ok(buffer) = self.returned.try_recv() {
            self.in_flight = self.in_flight.saturating_sub(1);
            self.idle = Some(buffer);
        }
        let Some(to_thread) = &self.to_thread else {
            return;
        };
        if self.in_flight > 0 {
            self.skipped += 1;
            return;
        }
        let mut snapshot = self.idle.take().unwrap_or_default();
        if let Err(e) = snapshot.copy_from(planner.sdf()) {
            self.failed += 1;
            if self.warn.ready("map copy") {
                warn!("map view: {e}");
            }
            self.idle = Some(snapshot);
            return;
        }
        let job = Job {
            snapshot,
            stamp_ns,
            seq: self.seq,
        };
        match to_thread.try_send(job) {
            Ok(()) => {
                self.in_flight += 1;
                self.seq += 1;
            }
            Err(TrySendError::Full(job)) => {
                self.skipped += 1;
                self.idle = Some(job.snapshot);
            }
            Err(TrySendError::Disconnected(_)) => {
                self.failed += 1;
                warn!("map view: the map thread has stopped; no more maps");
                self.to_thread = None;
            }
        }
    }

    /// Stops the thread (it finishes the map it has, a bounded piece of work: the
    /// publisher drops on congestion) and returns the counts.
    pub fn stop(mut self) -> MapViewCounts {
        self.to_thread = None;
        let mut counts = self
            .thread
            .take()
            .and_then(|t| t.join().ok())
            .unwrap_or_default();
        counts.skipped += self.skipped;
        counts.failed += self.failed;
        counts
    }
}

/// The map thread: each job's message made, encoded and published, its buffer handed back.
fn publish_maps(
    publisher: &Publisher<'static>,
    jobs: &Receiver<Job>,
    give_back: &mpsc::Sender<OccupancySnapshot>,
    planner_id: &str,
    max_voxels: usize,
    keep_nearest_to: &Point3<f64>,
) -> MapViewCounts {
    let mut counts = MapViewCounts::default();
    let mut warn = PerKind::new(Duration::from_secs(5));
    while let Ok(job) = jobs.recv() {
        let header = Header::new(job.stamp_ns, job.seq, WORLD_FRAME);
        let result = job
            .snapshot
            .to_wire(header, planner_id, max_voxels, keep_nearest_to)
            .map_err(|e| e.to_string())
            .and_then(|map| {
                publisher
                    .put(map.encode())
                    .wait()
                    .map_err(|e| format!("publishing: {e}"))
            });
        match result {
            Ok(()) => counts.sent += 1,
            Err(e) => {
                counts.failed += 1;
                if warn.ready("map") {
                    warn!("map view: {e} ({} failed so far)", counts.failed);
                }
            }
        }
        // The control loop may have stopped; then the buffer is simply dropped.
        let _ = give_back.send(job.snapshot);
    }
    counts
}
