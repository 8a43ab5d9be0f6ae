//! An MCAP recording: foxglove's MCAP sink on a [`Context`] of its own, zstd-compressed
//! chunks, message indexes, and a summary with the statistics, the chunk and metadata
//! indexes (`mcap::WriteOptions`' defaults, which the sink keeps). On that context live the
//! wire channels ([`WireChannels`]: every Zenoh key's FlatBuffers bytes with their binary
//! schema) and, when asked for, the channels for people ([`Scene`]), so one file holds both.
//!
//! [`Recorder::close`] finishes the file and reads its summary back: the counts it reports
//! are the file's own.

use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use foxglove::{
    Context, McapCompression, McapWriteOptions, McapWriterHandle, PartialMetadata, RawChannel,
    Schema,
};
use sightline_robot::RobotModel;

use crate::ViewError;
use crate::replay::{RecordedSchema, summary_of_file};
use crate::scene::{Scene, SceneOptions};
use crate::wire_channels::{WireChannels, WireStats};

/// How a recording is made.
#[derive(Clone, Default)]
pub struct RecordOptions {
    /// The channels for people ([`Scene`]: the arm's frames, the scene, depth images, the
    /// objective terms) beside the wire channels, for this robot.
    pub people_channels: Option<(Arc<RobotModel>, SceneOptions)>,
    /// zstd worker threads per file (0: compress on the logging thread). `None`: the `mcap`
    /// crate's default (one per physical core).
    pub compression_threads: Option<u32>,
    /// Log wire payloads without verifying them (only their file identifier is read).
    pub skip_verification: bool,
}

impl std::fmt::Debug for RecordOptions {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RecordOptions")
            .field("people_channels", &self.people_channels.is_some())
            .field("compression_threads", &self.compression_threads)
            .field("skip_verification", &self.skip_verification)
            .finish()
    }
}

/// One channel of a finished recording.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ChannelCount {
    pub topic: String,
    pub message_encoding: String,
    /// The schema's name (`None`: a channel without a schema).
    pub schema_name: Option<String>,
    pub messages: u64,
}

/// What a finished recording holds, read back from its summary.
#[derive(Debug, Clone, PartialEq)]
pub struct RecordSummary {
    pub path: PathBuf,
    /// The file's size.
    pub file_bytes: u64,
    /// Every message, on every channel.
    pub messages: u64,
    /// By topic (then schema).
    pub channels: Vec<ChannelCount>,
    /// First and last log time (ns), when there are messages.
    pub log_time_ns: Option<(u64, u64)>,
    /// The wire channels' own counts (what was turned away).
    pub wire: WireStats,
    /// Messages the channels for people could not use (recorded on the wire channels all
    /// the same), and the last one's error.
    pub scene_errors: u64,
    pub last_scene_error: Option<String>,
}

impl std::fmt::Display for RecordSummary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(
            f,
            "{}: {} messages on {} channels, {} bytes",
            self.path.display(),
            self.messages,
            self.channels.len(),
            self.file_bytes
        )?;
        if let Some((start, end)) = self.log_time_ns {
            writeln!(
                f,
                "  log time {:.3} s",
                end.saturating_sub(start) as f64 * 1e-9
            )?;
        }
        let width = self
            .channels
            .iter()
            .map(|c| c.topic.len())
            .max()
            .unwrap_or(0);
        for c in &self.channels {
            writeln!(
                f,
                "  {:<width$}  {:>8}  {} ({})",
                c.topic,
                c.messages,
                c.schema_name.as_deref().unwrap_or("no schema"),
                c.message_encoding,
            )?;
        }
        if self.wire.not_sightline > 0 || self.wire.invalid > 0 {
            writeln!(
                f,
                "  not recorded: {} payloads that are no Sightline message, {} that did not verify{}",
                self.wire.not_sightline,
                self.wire.invalid,
                self.wire
                    .last_rejected
                    .as_deref()
                    .map(|r| format!(" (last: {r})"))
                    .unwrap_or_default()
            )?;
        }
        if self.scene_errors > 0 {
            writeln!(
                f,
                "  {} messages the channels for people could not use (last: {})",
                self.scene_errors,
                self.last_scene_error.as_deref().unwrap_or("?")
            )?;
        }
        Ok(())
    }
}

/// An MCAP file being written.
pub struct Recorder {
    path: PathBuf,
    ctx: Arc<Context>,
    writer: McapWriterHandle<BufWriter<File>>,
    wire: WireChannels,
    scene: Option<Scene>,
    scene_errors: u64,
    last_scene_error: Option<String>,
    /// Payloads are verified before they are recorded.
    verify: bool,
    /// Channels of [`Recorder::log_raw`], by (topic, message encoding, schema name).
    raw_channels: HashMap<(String, String, Option<String>), Arc<RawChannel>>,
}

impl std::fmt::Debug for Recorder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Recorder")
            .field("path", &self.path)
            .field("wire", &self.wire)
            .field("scene", &self.scene.is_some())
            .finish_non_exhaustive()
    }
}

impl Recorder {
    /// Creates (or truncates) the MCAP file at `path` and starts recording into it.
    pub fn create(path: &Path, options: RecordOptions) -> Result<Self, ViewError> {
        let file = File::create(path).map_err(|source| ViewError::Io {
            path: path.to_owned(),
            source,
        })?;
        let ctx = Context::new();
        let mut write_options = McapWriteOptions::new()
            .compression(Some(McapCompression::Zstd))
            .emit_summary_records(true)
            .emit_summary_offsets(true)
            .emit_statistics(true)
            .emit_message_indexes(true)
            .emit_metadata_indexes(true);
        if let Some(threads) = options.compression_threads {
            write_options = write_options.compression_threads(threads);
        }
        let writer = ctx
            .mcap_writer_with_options(write_options)
            .create(BufWriter::new(file))
            .map_err(|e| ViewError::Mcap {
                context: format!("starting {}", path.display()),
                message: e.to_string(),
            })?;
        let wire = WireChannels::new(&ctx).with_verification(!options.skip_verification);
        let scene = options
            .people_channels
            .map(|(model, scene_options)| Scene::new(&ctx, model, scene_options));
        Ok(Self {
            path: path.to_owned(),
            ctx,
            writer,
            wire,
            scene,
            scene_errors: 0,
            last_scene_error: None,
            verify: !options.skip_verification,
            raw_channels: HashMap::new(),
        })
    }

    /// The context the recording's channels live on (another sink, such as a live view,
    /// may be added to it).
    pub fn context(&self) -> &Arc<Context> {
        &self.ctx
    }

    /// The file being written.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Records a wire message received on `key` at `log_time_ns` (ns since the Unix epoch):
    /// its bytes on the key's wire channel, and what the channels for people make of it.
    ///
    /// `Ok` when the bytes were recorded, or counted as no Sightline message (see
    /// [`wire_stats`](Self::wire_stats)); `Err` when they claim a Sightline type and do not
    /// verify (not recorded). What the channels for people could not use is counted apart
    /// ([`scene_errors`](Self::scene_errors)): the bytes are recorded all the same.
    pub fn ingest(&mut self, key: &str, payload: &[u8], log_time_ns: u64) -> Result<(), ViewError> {
        let sightline = sightline_schemas::bfbs::schema_for_buffer(payload).is_some();
        let Some(scene) = self.scene.as_mut().filter(|_| sightline) else {
            return self.wire.log(key, payload, log_time_ns);
        };
        // The scene decodes (verifies and validates) the message: decoded once.
        match scene.ingest(key, payload, log_time_ns) {
            Err(e @ ViewError::Wire { .. }) if self.verify => {
                self.wire.count_invalid(key, &e);
                Err(e)
            }
            Err(e) => {
                self.scene_errors += 1;
                self.last_scene_error = Some(e.to_string());
                self.wire.log_decoded(key, payload, log_time_ns)
            }
            Ok(()) => self.wire.log_decoded(key, payload, log_time_ns),
        }
    }

    /// Messages the channels for people could not use, and the last one's error.
    pub fn scene_errors(&self) -> (u64, Option<&str>) {
        (self.scene_errors, self.last_scene_error.as_deref())
    }

    /// Logs a message on a channel of its own kind: `topic` with `message_encoding` and
    /// `schema` (name, encoding, data), made on first use. For what is not a wire message:
    /// a JSON channel of one's own, or a message copied from another recording (a
    /// [`RecordedChannel`]'s topic, encoding and schema).
    pub fn log_raw(
        &mut self,
        topic: &str,
        message_encoding: &str,
        schema: Option<&RecordedSchema>,
        payload: &[u8],
        log_time_ns: u64,
    ) -> Result<(), ViewError> {
        let key = (
            topic.to_owned(),
            message_encoding.to_owned(),
            schema.map(|s| s.name.clone()),
        );
        let channel = match self.raw_channels.get(&key) {
            Some(channel) => channel.clone(),
            None => {
                let channel =
                    self.ctx
                        .channel_builder(topic)
                        .message_encoding(message_encoding)
                        .schema(schema.map(|s| {
                            Schema::new(s.name.clone(), s.encoding.clone(), s.data.clone())
                        }))
                        .build_raw()
                        .map_err(|e| ViewError::Other(format!("the channel for {topic}: {e}")))?;
                self.raw_channels.insert(key, channel.clone());
                channel
            }
        };
        channel.log_with_meta(payload, PartialMetadata::with_log_time(log_time_ns));
        Ok(())
    }

    /// Writes a metadata record (an empty map writes nothing).
    pub fn metadata(&mut self, name: &str, map: BTreeMap<String, String>) -> Result<(), ViewError> {
        self.writer
            .write_metadata(name, map)
            .map_err(|e| ViewError::Mcap {
                context: format!("writing metadata {name:?} to {}", self.path.display()),
                message: e.to_string(),
            })
    }

    /// What the wire channels logged and turned away so far.
    pub fn wire_stats(&self) -> &WireStats {
        self.wire.stats()
    }

    /// Finishes the chunk being written and flushes the file (the summary comes at
    /// [`close`](Self::close)).
    pub fn flush(&self) -> Result<(), ViewError> {
        self.writer.flush().map_err(|e| ViewError::Mcap {
            context: format!("flushing {}", self.path.display()),
            message: e.to_string(),
        })
    }

    /// Finishes the file (the last chunk, the summary, the footer), and reads its summary
    /// back.
    pub fn close(self) -> Result<RecordSummary, ViewError> {
        let Recorder {
            path,
            ctx,
            writer,
            wire,
            scene,
            scene_errors,
            last_scene_error,
            verify: _,
            raw_channels,
        } = self;
        drop(scene);
        drop(raw_channels);
        let buffered = writer.close().map_err(|e| ViewError::Mcap {
            context: format!("finishing {}", path.display()),
            message: e.to_string(),
        })?;
        let file = buffered.into_inner().map_err(|e| ViewError::Io {
            path: path.clone(),
            source: e.into_error(),
        })?;
        file.sync_all().map_err(|source| ViewError::Io {
            path: path.clone(),
            source,
        })?;
        drop(ctx);
        let file_bytes = file
            .metadata()
            .map_err(|source| ViewError::Io {
                path: path.clone(),
                source,
            })?
            .len();
        drop(file);
        let summary = summary_of_file(&path)?.ok_or_else(|| ViewError::Mcap {
            context: format!("reading back {}", path.display()),
            message: "the finished file has no summary section".into(),
        })?;
        let stats = summary.stats.clone().ok_or_else(|| ViewError::Mcap {
            context: format!("reading back {}", path.display()),
            message: "the finished file's summary has no statistics".into(),
        })?;
        let mut channels: Vec<ChannelCount> = summary
            .channels
            .values()
            .map(|c| ChannelCount {
                topic: c.topic.clone(),
                message_encoding: c.message_encoding.clone(),
                schema_name: c.schema.as_ref().map(|s| s.name.clone()),
                messages: stats
                    .channel_message_counts
                    .get(&c.id)
                    .copied()
                    .unwrap_or(0),
            })
            .collect();
        channels.sort_by(|a, b| (&a.topic, &a.schema_name).cmp(&(&b.topic, &b.schema_name)));
        Ok(RecordSummary {
            path,
            file_bytes,
            messages: stats.message_count,
            channels,
            log_time_ns: (stats.message_count > 0)
                .then_some((stats.message_start_time, stats.message_end_time)),
            wire: wire.stats().clone(),
            scene_errors,
            last_scene_error,
        })
    }
}
