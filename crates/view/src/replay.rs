//! Reading an MCAP recording back (the `mcap` crate): its channels, its metadata records,
//! its statistics, and its messages in log-time order.
//!
//! The file is read into memory. With a summary (what [`Recorder`](crate::record::Recorder)
//! always writes) the messages come through the chunk indexes in log-time order, one chunk
//! decompressed at a time (overlapping chunks merged). Without one (a recording that was
//! never finished) the file is read from the front, its messages collected and sorted by
//! log time (file order among equal times), and whatever cannot be read ends the stream with
//! an error after the messages before it.

use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::{Read, Seek};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use mcap::Summary;
use mcap::records::Record;
use mcap::sans_io::indexed_reader::{IndexedReadEvent, IndexedReader, IndexedReaderOptions};
use mcap::sans_io::summary_reader::{SummaryReadEvent, SummaryReader};

use crate::ViewError;

/// The largest record (a chunk, compressed or not) read: far above what a recording
/// holds (1 MiB chunks, messages of a few MiB), so that a corrupt index cannot make the
/// reader allocate without bound.
pub const MAX_RECORD_BYTES: usize = 1 << 30;

/// One message of a recording.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RecordedMessage {
    pub topic: String,
    pub message_encoding: String,
    /// The channel's schema's name (`None`: no schema).
    pub schema_name: Option<String>,
    pub log_time_ns: u64,
    pub publish_time_ns: u64,
    pub sequence: u32,
    pub data: Vec<u8>,
}

/// One channel of a recording.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RecordedChannel {
    pub id: u16,
    pub topic: String,
    pub message_encoding: String,
    pub schema: Option<RecordedSchema>,
    pub metadata: BTreeMap<String, String>,
}

/// A channel's schema.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RecordedSchema {
    pub name: String,
    pub encoding: String,
    pub data: Vec<u8>,
}

/// A metadata record.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RecordedMetadata {
    pub name: String,
    pub map: BTreeMap<String, String>,
}

fn mcap_error(path: &Path, what: &str, e: impl std::fmt::Display) -> ViewError {
    ViewError::Mcap {
        context: format!("{}: {what}", path.display()),
        message: e.to_string(),
    }
}

/// The summary section of the MCAP file at `path` (`None`: it has none), read from the
/// file's end without reading the rest.
pub fn summary_of_file(path: &Path) -> Result<Option<Summary>, ViewError> {
    let io = |source| ViewError::Io {
        path: path.to_owned(),
        source,
    };
    let mut file = File::open(path).map_err(io)?;
    let size = file.metadata().map_err(io)?.len();
    let mut reader = SummaryReader::new_with_options(
        mcap::sans_io::summary_reader::SummaryReaderOptions::default().with_file_size(size),
    );
    while let Some(event) = reader.next_event() {
        match event.map_err(|e| mcap_error(path, "reading the summary", e))? {
            SummaryReadEvent::ReadRequest(n) => {
                let read = file.read(reader.insert(n)).map_err(io)?;
                reader.notify_read(read);
            }
            SummaryReadEvent::SeekRequest(to) => {
                let at = file.seek(to).map_err(io)?;
                reader.notify_seeked(at);
            }
        }
    }
    Ok(reader.finish())
}

/// An MCAP file, read into memory.
pub struct Recording {
    path: PathBuf,
    data: Vec<u8>,
    summary: Option<Summary>,
}

impl std::fmt::Debug for Recording {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Recording")
            .field("path", &self.path)
            .field("bytes", &self.data.len())
            .field("summary", &self.summary.is_some())
            .finish()
    }
}

impl Recording {
    /// Reads the file at `path`; an error if it is no MCAP file.
    pub fn open(path: &Path) -> Result<Self, ViewError> {
        let data = std::fs::read(path).map_err(|source| ViewError::Io {
            path: path.to_owned(),
            source,
        })?;
        Self::from_bytes(path, data)
    }

    /// A recording from its bytes; `path` names it in errors.
    pub fn from_bytes(path: &Path, data: Vec<u8>) -> Result<Self, ViewError> {
        if !data.starts_with(mcap::MAGIC) {
            return Err(mcap_error(
                path,
                "reading the header",
                "not an MCAP file (no magic bytes at the start)",
            ));
        }
        // A file that does not end with the magic was never finished: it has no summary.
        let summary = if data.len() >= 2 * mcap::MAGIC.len() && data.ends_with(mcap::MAGIC) {
            Summary::read(&data).map_err(|e| mcap_error(path, "reading the summary", e))?
        } else {
            None
        };
        Ok(Self {
            path: path.to_owned(),
            data,
            summary,
        })
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The file's size.
    pub fn len(&self) -> usize {
        self.data.len()
    }

    pub fn is_empty(&self) -> bool {
        self.data.is_empty()
    }

    /// The summary section, when the file has one.
    pub fn summary(&self) -> Option<&Summary> {
        self.summary.as_ref()
    }

    /// The summary's statistics, when the file has them.
    pub fn statistics(&self) -> Option<&mcap::records::Statistics> {
        self.summary.as_ref().and_then(|s| s.stats.as_ref())
    }

    /// Every channel, by id.
    pub fn channels(&self) -> Result<Vec<RecordedChannel>, ViewError> {
        let channels: Vec<Arc<mcap::Channel<'_>>> = match &self.summary {
            Some(summary) => summary.channels.values().cloned().collect(),
            None => {
                let mut seen = HashMap::new();
                for message in mcap::MessageStream::new(&self.data)
                    .map_err(|e| mcap_error(&self.path, "reading the messages", e))?
                {
                    // An unfinished file ends where it ends: its channels are those before.
                    let Ok(message) = message else { break };
                    seen.entry(message.channel.id)
                        .or_insert_with(|| message.channel.clone());
                }
                seen.into_values().collect()
            }
        };
        let mut out: Vec<RecordedChannel> = channels.iter().map(|c| recorded_channel(c)).collect();
        out.sort_by_key(|c| c.id);
        Ok(out)
    }

    /// Every metadata record, in file order.
    pub fn metadata(&self) -> Result<Vec<RecordedMetadata>, ViewError> {
        let error = |e| mcap_error(&self.path, "reading the metadata", e);
        match &self.summary {
            Some(summary) if !summary.metadata_indexes.is_empty() => {
                let mut indexes = summary.metadata_indexes.clone();
                indexes.sort_by_key(|i| i.offset);
                indexes
                    .iter()
                    .map(|index| {
                        mcap::read::metadata(&self.data, index)
                            .map(|m| RecordedMetadata {
                                name: m.name,
                                map: m.metadata,
                            })
                            .map_err(error)
                    })
                    .collect()
            }
            _ => {
                let mut out = Vec::new();
                for record in mcap::read::LinearReader::new(&self.data).map_err(error)? {
                    match record {
                        Ok(Record::Metadata(m)) => out.push(RecordedMetadata {
                            name: m.name,
                            map: m.metadata,
                        }),
                        Ok(_) => {}
                        // An unfinished file ends where it ends.
                        Err(_) if self.summary.is_none() => break,
                        Err(e) => return Err(error(e)),
                    }
                }
                Ok(out)
            }
        }
    }

    /// The metadata record named `name` (the first, if there are several).
    pub fn metadata_named(&self, name: &str) -> Result<Option<RecordedMetadata>, ViewError> {
        Ok(self.metadata()?.into_iter().find(|m| m.name == name))
    }

    /// Every message in log-time order (file order among equal times).
    pub fn messages(&self) -> Messages<'_> {
        let state = match &self.summary {
            Some(summary) if !summary.chunk_indexes.is_empty() => {
                let options =
                    IndexedReaderOptions::new().with_record_length_limit(MAX_RECORD_BYTES);
                match IndexedReader::new_with_options(summary, options) {
                    Ok(reader) => State::Indexed {
                        reader: Box::new(reader),
                        channels: summary
                            .channels
                            .iter()
                            .map(|(id, c)| (*id, recorded_channel(c)))
                            .collect(),
                    },
                    Err(e) => {
                        State::Failed(Some(mcap_error(&self.path, "reading the chunk indexes", e)))
                    }
                }
            }
            Some(summary) if summary.stats.as_ref().is_some_and(|s| s.message_count == 0) => {
                State::Sorted(Vec::new().into_iter())
            }
            _ => State::Sorted(self.linear_sorted().into_iter()),
        };
        Messages {
            recording: self,
            state,
        }
    }

    /// Every message read from the front, sorted by log time; an error that stops the
    /// reading comes last.
    fn linear_sorted(&self) -> Vec<Result<RecordedMessage, ViewError>> {
        let error = |e| mcap_error(&self.path, "reading the messages", e);
        let stream = match mcap::MessageStream::new(&self.data) {
            Ok(s) => s,
            Err(e) => return vec![Err(error(e))],
        };
        let mut messages = Vec::new();
        let mut failure = None;
        for message in stream {
            match message {
                Ok(m) => messages.push(RecordedMessage {
                    topic: m.channel.topic.clone(),
                    message_encoding: m.channel.message_encoding.clone(),
                    schema_name: m.channel.schema.as_ref().map(|s| s.name.clone()),
                    log_time_ns: m.log_time,
                    publish_time_ns: m.publish_time,
                    sequence: m.sequence,
                    data: m.data.into_owned(),
                }),
                Err(e) => {
                    failure = Some(error(e));
                    break;
                }
            }
        }
        messages.sort_by_key(|m| m.log_time_ns);
        let mut out: Vec<Result<RecordedMessage, ViewError>> =
            messages.into_iter().map(Ok).collect();
        out.extend(failure.map(Err));
        out
    }
}

fn recorded_channel(c: &mcap::Channel<'_>) -> RecordedChannel {
    RecordedChannel {
        id: c.id,
        topic: c.topic.clone(),
        message_encoding: c.message_encoding.clone(),
        schema: c.schema.as_ref().map(|s| RecordedSchema {
            name: s.name.clone(),
            encoding: s.encoding.clone(),
            data: s.data.to_vec(),
        }),
        metadata: c.metadata.clone(),
    }
}

enum State {
    Indexed {
        reader: Box<IndexedReader>,
        channels: HashMap<u16, RecordedChannel>,
    },
    Sorted(std::vec::IntoIter<Result<RecordedMessage, ViewError>>),
    /// An error to yield, then the end.
    Failed(Option<ViewError>),
}

/// A recording's messages in log-time order; after an error, nothing more.
pub struct Messages<'a> {
    recording: &'a Recording,
    state: State,
}

impl Iterator for Messages<'_> {
    type Item = Result<RecordedMessage, ViewError>;

    fn next(&mut self) -> Option<Self::Item> {
        let path = &self.recording.path;
        let data = &self.recording.data;
        let result = match &mut self.state {
            State::Sorted(messages) => return messages.next(),
            State::Failed(error) => return error.take().map(Err),
            State::Indexed { reader, channels } => loop {
                let event = match reader.next_event()? {
                    Ok(event) => event,
                    Err(e) => break Err(mcap_error(path, "reading a chunk", e)),
                };
                match event {
                    IndexedReadEvent::ReadChunkRequest { offset, length } => {
                        let chunk = usize::try_from(offset)
                            .ok()
                            .and_then(|start| data.get(start..start.checked_add(length)?));
                        let Some(chunk) = chunk else {
                            break Err(mcap_error(
                                path,
                                "reading a chunk",
                                format!(
                                    "the chunk index points at bytes {offset}..+{length}, past the file's {} bytes",
                                    data.len()
                                ),
                            ));
                        };
                        if let Err(e) = reader.insert_chunk_record_data(offset, chunk) {
                            break Err(mcap_error(
                                path,
                                &format!("decompressing the chunk at byte {offset}"),
                                e,
                            ));
                        }
                    }
                    IndexedReadEvent::Message { header, data } => {
                        let Some(channel) = channels.get(&header.channel_id) else {
                            break Err(mcap_error(
                                path,
                                "reading a message",
                                format!(
                                    "message {} is on channel {}, which the summary does not list",
                                    header.sequence, header.channel_id
                                ),
                            ));
                        };
                        break Ok(RecordedMessage {
                            topic: channel.topic.clone(),
                            message_encoding: channel.message_encoding.clone(),
                            schema_name: channel.schema.as_ref().map(|s| s.name.clone()),
                            log_time_ns: header.log_time,
                            publish_time_ns: header.publish_time,
                            sequence: header.sequence,
                            data: data.to_vec(),
                        });
                    }
                }
            },
        };
        if result.is_err() {
            self.state = State::Failed(None);
        }
        Some(result)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_file_that_is_no_mcap_is_refused_with_its_path() {
        let error = Recording::from_bytes(Path::new("x.mcap"), b"hello".to_vec()).unwrap_err();
        assert!(error.to_string().contains("x.mcap"), "{error}");
    }

    #[test]
    fn messages_written_out_of_order_come_back_in_log_time_order_with_or_without_a_summary() {
        let mut buffer = std::io::Cursor::new(Vec::new());
        {
            let mut writer = mcap::WriteOptions::new()
                .chunk_size(Some(64))
                .create(&mut buffer)
                .unwrap();
            let channel = writer.add_channel(0, "t", "raw", &BTreeMap::new()).unwrap();
            for (i, t) in [5u64, 1, 9, 3, 3, 7].iter().enumerate() {
                writer
                    .write_to_known_channel(
                        &mcap::records::MessageHeader {
                            channel_id: channel,
                            sequence: i as u32,
                            log_time: *t,
                            publish_time: *t,
                        },
                        &[i as u8; 40],
                    )
                    .unwrap();
            }
            writer
                .write_metadata(&mcap::records::Metadata {
                    name: "m".into(),
                    metadata: BTreeMap::from([("k".into(), "v".into())]),
                })
                .unwrap();
            writer.finish().unwrap();
        }
        let bytes = buffer.into_inner();
        let finished = Recording::from_bytes(Path::new("a.mcap"), bytes.clone()).unwrap();
        assert!(finished.summary().is_some());
        let times = |r: &Recording| -> Vec<(u64, u32)> {
            r.messages()
                .map(|m| {
                    let m = m.unwrap();
                    (m.log_time_ns, m.sequence)
                })
                .collect()
        };
        let expected = vec![(1, 1), (3, 3), (3, 4), (5, 0), (7, 5), (9, 2)];
        assert_eq!(times(&finished), expected);
        assert_eq!(
            finished.metadata().unwrap(),
            vec![RecordedMetadata {
                name: "m".into(),
                map: BTreeMap::from([("k".into(), "v".into())]),
            }]
        );
        // Cut before the summary: read from the front, sorted.
        let data_end = mcap::read::footer(&bytes).unwrap().summary_start as usize;
        let cut = Recording::from_bytes(Path::new("b.mcap"), bytes[..data_end].to_vec()).unwrap();
        assert!(cut.summary().is_none());
        let read: Vec<_> = cut.messages().collect();
        let ok: Vec<(u64, u32)> = read
            .iter()
            .filter_map(|m| m.as_ref().ok())
            .map(|m| (m.log_time_ns, m.sequence))
            .collect();
        assert_eq!(ok, expected);
        assert_eq!(cut.metadata().unwrap().len(), 1);
        assert_eq!(cut.channels().unwrap().len(), 1);
    }
}
