//! MCAP recording and reading, in rosbag2's conventions: profile `ros2`, message encoding
//! `cdr`, schemas `ros2msg` with full definitions, so Foxglove, `rosbags` and
//! `mcap-ros2-support` read the files.
//!
//! A plume recording also carries what a replay needs to run exactly as the live run did:
//! a metadata record `plume.session` (the bridge's parameters and topics, as JSON), the policy
//! file as attachment `policy.plume` when one was used, and the restored state as attachment
//! `resume.state` when the run continued a saved search.
//!
//! Messages go into zstd chunks, each followed by its message indexes, and a finished file
//! ends with a summary (statistics, chunk indexes), so that indexed readers (Foxglove's
//! `McapIndexedReader`, Python's `SeekingReader`) find every message without a full read. A
//! chunk is closed and written whole at the end of every step ([`Recorder::end_step`]) and
//! held in memory until then, never written half: a recording cut short by a crash (no summary)
//! still reads, linearly, up to its last completed step.

use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::BufWriter;
use std::path::Path;

use crate::error::{Context as _, Result};
use std::io::Read;

use mcap::records::{MessageHeader, Metadata, Record};
use mcap::sans_io::{LinearReadEvent, LinearReader as SansIoReader, LinearReaderOptions};
use serde::{Deserialize, Serialize};

use crate::inputs::{Input, InputKind, InputMessage, MessageVisitor};
use crate::logic::{BridgeConfig, Emitted, Output};
use crate::msgs::RosMessage;

/// The ROS topics the bridge uses (a missing field takes its default).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct Topics {
    /// `olfaction_msgs/GasSensor` readings in.
    pub gas: String,
    /// `std_msgs/Float32` concentrations (ppm) in.
    pub concentration: String,
    /// `geometry_msgs/PoseStamped` in.
    pub pose: String,
    /// `nav_msgs/Odometry` in.
    pub odometry: String,
    /// `geometry_msgs/Twist` out.
    pub cmd_vel: String,
    /// `geometry_msgs/PoseStamped` goals out.
    pub goal: String,
    /// `diagnostic_msgs/DiagnosticStatus` out.
    pub status: String,
    /// `nav_msgs/OccupancyGrid` belief out.
    pub belief: String,
}

impl Default for Topics {
    fn default() -> Self {
        Topics {
            gas: "/PID/Sensor_reading".into(),
            concentration: "/odor".into(),
            pose: "/pose".into(),
            odometry: "/odom".into(),
            cmd_vel: "/cmd_vel".into(),
            goal: "/plume/goal".into(),
            status: "/plume/status".into(),
            belief: "/plume/belief".into(),
        }
    }
}

/// The MCAP file to read at `path`: the file itself, or, for a rosbag2 bag directory (its
/// `metadata.yaml` beside the storage files), its one `.mcap` file.
pub fn bag_file(path: &Path) -> Result<std::path::PathBuf> {
    if !path.is_dir() {
        return Ok(path.to_owned());
    }
    let mut files: Vec<std::path::PathBuf> = std::fs::read_dir(path)
        .with_context(|| format!("reading the bag directory {}", path.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "mcap"))
        .collect();
    files.sort();
    match files.as_slice() {
        [one] => Ok(one.clone()),
        [] => Err(crate::error::format_error!(
            "{} holds no .mcap file (only MCAP-stored bags are read)",
            path.display()
        )),
        many => Err(crate::error::invalid!(
            "{} holds {} .mcap files: give the one to replay",
            path.display(),
            many.len()
        )),
    }
}

/// The uncompressed size at which a chunk closes even within a step, bytes.
pub const MAX_CHUNK_BYTES: u64 = 1 << 20;

/// What a replay needs besides the messages.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SessionInfo {
    /// The bridge's parameters.
    pub config: BridgeConfig,
    /// The topics.
    pub topics: Topics,
    /// The logical time the search started, ns.
    pub start_ns: u64,
    /// plume-bridge's version that recorded it.
    pub recorder: String,
}

/// The metadata record's name.
pub const SESSION_METADATA: &str = "plume.session";
/// The policy file attachment's name.
pub const POLICY_ATTACHMENT: &str = "policy.plume";
/// The restored-state attachment's name.
pub const RESUME_ATTACHMENT: &str = "resume.state";

/// Writes a session as it happens.
pub struct Recorder {
    writer: mcap::Writer<BufWriter<File>>,
    channels: HashMap<String, u16>,
    schemas: HashMap<String, u16>,
    sequence: u32,
}

impl Recorder {
    /// Creates `path` and writes the session's metadata and attachments.
    pub fn create(
        path: &Path,
        info: &SessionInfo,
        policy_file: Option<&[u8]>,
        resume_state: Option<&[u8]>,
    ) -> Result<Recorder> {
        let file = File::create(path).with_context(|| format!("creating {}", path.display()))?;
        let mut writer = mcap::WriteOptions::new()
            .profile("ros2")
            .library(format!("plume-bridge {}", env!("CARGO_PKG_VERSION")))
            .use_chunks(true)
            // A chunk is built in memory and written in one piece when it closes: the file
            // never holds half a chunk (with seeking, the writer would stream it out with a
            // placeholder header and patch that at the end).
            .disable_seeking(true)
            .compression(Some(mcap::Compression::Zstd))
            // No compression worker threads on the robot's computer: a step's chunk is small.
            .compression_threads(0)
            // Steps close chunks; this bounds one that a long wait between steps (readings
            // streaming in, no decision) would grow.
            .chunk_size(Some(MAX_CHUNK_BYTES))
            .create(BufWriter::new(file))?;
        let mut metadata = BTreeMap::new();
        metadata.insert("session".to_owned(), serde_json::to_string(info)?);
        writer.write_metadata(&Metadata {
            name: SESSION_METADATA.to_owned(),
            metadata,
        })?;
        for (name, bytes) in [
            (POLICY_ATTACHMENT, policy_file),
            (RESUME_ATTACHMENT, resume_state),
        ] {
            if let Some(bytes) = bytes {
                writer.attach(&mcap::Attachment {
                    log_time: info.start_ns,
                    create_time: info.start_ns,
                    name: name.to_owned(),
                    media_type: "application/octet-stream".to_owned(),
                    data: bytes.into(),
                })?;
            }
        }
        Ok(Recorder {
            writer,
            channels: HashMap::new(),
            schemas: HashMap::new(),
            sequence: 0,
        })
    }

    /// Records `message` on `topic` at `time_ns`.
    pub fn record<M: RosMessage>(&mut self, topic: &str, time_ns: u64, message: &M) -> Result<()> {
        let payload = crate::msgs::encode(message)?;
        self.record_payload::<M>(topic, time_ns, &payload)
    }

    /// Records an already encoded `payload` of type `M`.
    pub fn record_payload<M: RosMessage>(
        &mut self,
        topic: &str,
        time_ns: u64,
        payload: &[u8],
    ) -> Result<()> {
        let channel_id = match self.channels.get(topic) {
            Some(&id) => id,
            None => {
                let schema_name = M::schema_name();
                let schema_id = match self.schemas.get(&schema_name) {
                    Some(&id) => id,
                    None => {
                        let id = self.writer.add_schema(
                            &schema_name,
                            "ros2msg",
                            M::definition().as_bytes(),
                        )?;
                        self.schemas.insert(schema_name, id);
                        id
                    }
                };
                let id = self
                    .writer
                    .add_channel(schema_id, topic, "cdr", &BTreeMap::new())?;
                self.channels.insert(topic.to_owned(), id);
                id
            }
        };
        self.sequence = self.sequence.wrapping_add(1);
        self.writer.write_to_known_channel(
            &MessageHeader {
                channel_id,
                sequence: self.sequence,
                log_time: time_ns,
                publish_time: time_ns,
            },
            payload,
        )?;
        Ok(())
    }

    /// Records a bridge input on its topic.
    pub fn record_input(&mut self, topics: &Topics, time_ns: u64, input: &Input) -> Result<()> {
        struct RecordOn<'r> {
            recorder: &'r mut Recorder,
            topics: &'r Topics,
            time_ns: u64,
        }
        impl MessageVisitor for RecordOn<'_> {
            type Output = Result<()>;
            fn visit<M: InputMessage>(self, kind: InputKind, message: &M) -> Result<()> {
                self.recorder
                    .record(kind.topic(self.topics), self.time_ns, message)
            }
        }
        input.visit_message(RecordOn {
            recorder: self,
            topics,
            time_ns,
        })
    }

    /// Records a bridge output on its topic, at its logical time.
    pub fn record_output(&mut self, topics: &Topics, e: &Emitted) -> Result<()> {
        let t = e.time_ns;
        match &e.output {
            Output::Cmd(m) => self.record(&topics.cmd_vel, t, m),
            Output::Goal(m) => self.record(&topics.goal, t, m),
            Output::Status(m) => {
                // As published: on the status topic and as the diagnostics array.
                self.record(&topics.status, t, m)?;
                self.record(
                    crate::msgs::DIAGNOSTICS_TOPIC,
                    t,
                    &crate::msgs::DiagnosticArray::of(m, t),
                )
            }
            Output::Belief(m) => self.record(&topics.belief, t, m),
        }
    }

    /// Ends a step: closes the current chunk and writes it, with its message indexes, to the
    /// file, so that a crash after this loses nothing recorded before it.
    pub fn end_step(&mut self) -> Result<()> {
        self.writer.flush()?;
        Ok(())
    }

    /// Writes the summary and closes the file.
    pub fn finish(mut self) -> Result<()> {
        self.writer.finish()?;
        Ok(())
    }
}

/// One recorded message.
#[derive(Clone, Debug)]
pub struct RecordedMessage {
    /// Topic.
    pub topic: String,
    /// Schema name (`pkg/msg/Type`), empty without a schema.
    pub schema: String,
    /// Message encoding.
    pub encoding: String,
    /// Log time, ns.
    pub log_time: u64,
    /// CDR payload.
    pub payload: Vec<u8>,
}

/// A recording read into memory.
#[derive(Clone, Debug, Default)]
pub struct Session {
    /// The plume metadata, if the file has it.
    pub info: Option<SessionInfo>,
    /// The messages, in file order.
    pub messages: Vec<RecordedMessage>,
    /// Attachments by name.
    pub attachments: HashMap<String, Vec<u8>>,
    /// Why reading stopped early (a truncated or corrupt file), with what was read kept.
    pub damage: Option<String>,
    /// Messages of types the bridge does not use, counted but not kept.
    pub dropped: usize,
    /// The first and last log times of all messages, ns.
    pub log_times: Option<(u64, u64)>,
}

impl Session {
    /// Reads `path`, streaming: memory holds the messages the bridge uses, not the file.
    pub fn read_file(path: &Path) -> Result<Session> {
        let file = File::open(path).with_context(|| format!("reading {}", path.display()))?;
        let len = file.metadata().map_or(usize::MAX, |m| m.len() as usize);
        Session::read_from(std::io::BufReader::new(file), len)
            .with_context(|| format!("reading {}", path.display()))
    }

    /// Reads a recording from its bytes.
    pub fn read(bytes: &[u8]) -> Result<Session> {
        Session::read_from(bytes, bytes.len())
    }

    /// Reads a recording of `len` bytes from `input`. Damage after the first record is not an
    /// error here: what was readable is kept and the damage described in
    /// [`Session::damage`]. Records are bounded by the file's length (a corrupt length field
    /// cannot make the reader allocate more), chunks are unpacked as they come, and the
    /// payloads of message types the bridge does not know (camera images, say) are not kept.
    /// The data section's CRC and every chunk's are checked where the writer stored them: a
    /// flipped bit is damage, reported, not a different recording replayed.
    pub fn read_from(mut input: impl Read, len: usize) -> Result<Session> {
        let mut magic = [0u8; 8];
        let got = read_up_to(&mut input, &mut magic)?;
        crate::error::ensure_format!(
            got == magic.len() && magic == *mcap::MAGIC,
            "not an MCAP file (no magic at the start)"
        );
        // A record longer than the file is corrupt, except inside compressed chunks, where a
        // large message (an image, a point cloud) may well be: those are allowed up to a cap.
        // The magic is handed to the reader too: the data section's CRC covers it.
        let mut input = std::io::Read::chain(&magic[..], input);
        let options = LinearReaderOptions::default()
            .with_emit_chunks(false)
            .with_validate_chunk_crcs(true)
            .with_validate_data_section_crc(true)
            .with_record_length_limit(len.max(MAX_CHUNKED_RECORD));
        let mut stream = SansIoReader::new_with_options(options);
        let mut reader = SessionReader::default();
        let mut consumed = 0;
        while let Some(event) = stream.next_event() {
            match event {
                Ok(LinearReadEvent::ReadRequest(need)) => {
                    // The reader asks for what the next record says it holds: more than the
                    // file has left is a corrupt length, refused before it is allocated.
                    let left = len.saturating_sub(consumed);
                    if need > left {
                        reader.damage(format!(
                            "a record claims {need} bytes where the file has {left} left (truncated, or a corrupt length)"
                        ));
                        break;
                    }
                    let n = read_up_to(&mut input, stream.insert(need))?;
                    consumed += n;
                    stream.notify_read(n);
                }
                Ok(LinearReadEvent::Record { opcode, data }) => {
                    match mcap::parse_record(opcode, data) {
                        Ok(record) => {
                            if !reader.absorb(record)? {
                                break;
                            }
                        }
                        Err(e) => {
                            reader.damage(format!("unreadable record: {e}"));
                            break;
                        }
                    }
                }
                Err(e) => {
                    reader.damage(format!("unreadable: {e}"));
                    break;
                }
            }
        }
        let mut session = reader.session;
        if session.damage.is_none() && !reader.ended {
            session.damage = Some(format!(
                "file ends after {} messages without its data-end record (truncated)",
                session.messages.len()
            ));
        }
        Ok(session)
    }

    /// The recorded span, ns (first to last message, kept or not).
    pub fn span_ns(&self) -> u64 {
        match self.log_times {
            Some((first, last)) => last - first,
            None => 0,
        }
    }
}

/// The longest record read from inside a compressed chunk, bytes.
const MAX_CHUNKED_RECORD: usize = 256 << 20;

/// Reads until `buf` is full or the input ends; the bytes read.
fn read_up_to(input: &mut impl Read, buf: &mut [u8]) -> Result<usize> {
    let mut n = 0;
    while n < buf.len() {
        match input.read(&mut buf[n..]) {
            Ok(0) => break,
            Ok(k) => n += k,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e.into()),
        }
    }
    Ok(n)
}

/// Whether the bridge reads messages of the schema `name` (an empty name: no schema, kept).
fn known_schema(name: &str) -> bool {
    use crate::inputs::is_schema_of;
    use crate::msgs::{DiagnosticArray, DiagnosticStatus, OccupancyGrid, PoseStamped, Twist};
    // The inputs, and the outputs (which a replay compares).
    name.is_empty()
        || InputKind::ALL.iter().any(|kind| kind.is_schema(name))
        || is_schema_of::<Twist>(name)
        || is_schema_of::<PoseStamped>(name)
        || is_schema_of::<DiagnosticStatus>(name)
        || is_schema_of::<DiagnosticArray>(name)
        || is_schema_of::<OccupancyGrid>(name)
}

#[derive(Default)]
struct SessionReader {
    session: Session,
    schemas: HashMap<u16, String>,
    channels: HashMap<u16, (String, String, String)>,
    ended: bool,
    /// Messages read (kept or not).
    messages: u64,
    /// Messages read since the last chunk's message indexes.
    since_indexes: u64,
    /// Entries of the message indexes being read (those after one chunk), if any.
    indexed: Option<u64>,
}

impl SessionReader {
    fn damage(&mut self, what: String) {
        let n = self.session.messages.len();
        self.session.damage = Some(format!("after {n} messages: {what}"));
    }

    /// Takes one record in; `false` when reading must stop (damage).
    ///
    /// Beyond the CRCs, the counts are checked: the message indexes written after a chunk list
    /// its messages, and the summary's statistics count the file's; a chunk whose length field
    /// was zeroed (no CRC covers it) would otherwise drop its messages without a word.
    fn absorb(&mut self, record: Record<'_>) -> Result<bool> {
        if let Record::MessageIndex(index) = &record {
            *self.indexed.get_or_insert(0) += index.records.len() as u64;
            return Ok(true);
        }
        if let Some(indexed) = self.indexed.take() {
            // Fewer messages than listed is a chunk that lost some. More can be legitimate:
            // messages outside chunks (the format allows them) are counted here too.
            let read = std::mem::take(&mut self.since_indexes);
            if read < indexed {
                self.damage(format!(
                    "a chunk's message indexes list {indexed} messages, the chunk holds {read}"
                ));
                return Ok(false);
            }
        }
        match record {
            Record::Schema { header, .. } => {
                self.schemas.insert(header.id, header.name.clone());
            }
            Record::Channel(c) => {
                let schema = self.schemas.get(&c.schema_id).cloned().unwrap_or_default();
                self.channels
                    .insert(c.id, (c.topic, schema, c.message_encoding));
            }
            Record::Message { header, data } => {
                self.messages += 1;
                self.since_indexes += 1;
                let Some((topic, schema, encoding)) = self.channels.get(&header.channel_id) else {
                    self.damage(format!(
                        "a message on unknown channel {}",
                        header.channel_id
                    ));
                    return Ok(false);
                };
                let t = header.log_time;
                self.session.log_times = Some(match self.session.log_times {
                    Some((first, last)) => (first.min(t), last.max(t)),
                    None => (t, t),
                });
                if !known_schema(schema) {
                    self.session.dropped += 1;
                    return Ok(true);
                }
                self.session.messages.push(RecordedMessage {
                    topic: topic.clone(),
                    schema: schema.clone(),
                    encoding: encoding.clone(),
                    log_time: header.log_time,
                    payload: data.into_owned(),
                });
            }
            Record::Metadata(m) if m.name == SESSION_METADATA => {
                let json = m
                    .metadata
                    .get("session")
                    .context("plume.session metadata without its 'session' entry")?;
                self.session.info =
                    Some(serde_json::from_str(json).context("plume.session metadata")?);
            }
            Record::Attachment { header, data, .. } => {
                self.session
                    .attachments
                    .insert(header.name, data.into_owned());
            }
            Record::Statistics(stats) if stats.message_count != self.messages => {
                self.damage(format!(
                    "the summary counts {} messages, the data section holds {}",
                    stats.message_count, self.messages
                ));
                return Ok(false);
            }
            Record::DataEnd(_) | Record::Footer(_) => self.ended = true,
            _ => {}
        }
        Ok(true)
    }
}
