//! `sightline ros2 decode | encode | key | echo`: ROS 2 messages and rmw_zenoh keys by hand.
//!
//! The JSON form is `sightline_wire::ros2::msg`'s: field names as in the `.msg` files, nested
//! messages as objects, arrays (`uint8[]` included) as lists. Every bad input (an unknown type,
//! JSON that is not the message, a payload that is not the type) is exit status 2 with the
//! reason; `echo` exits 1 when nothing arrived before its timeout.

use std::io::{Read, Write};
use std::time::Duration;

use anyhow::{Context, anyhow};
use clap::Args;
use serde::Serialize;
use serde_json::Value;
use sightline_transport::process::shutdown_signal;
use sightline_transport::ros2::{
    Attachment, fully_qualified, message_type_of_key, topic_key, topic_key_any_type,
};
use sightline_transport::zenoh::sample::Sample;
use sightline_transport::{DefaultEndpoints, ZenohArgs};
use sightline_wire::ros2::{MessageType, RosMessage, TypeVisitor, cdr, msg};

use crate::exit::CliError;

#[derive(Debug, Args)]
pub struct DecodeArgs {
    /// The message type, e.g. sensor_msgs/msg/JointState.
    #[arg(value_name = "TYPE")]
    pub r#type: String,
}

#[derive(Debug, Args)]
pub struct EncodeArgs {
    /// The message type, e.g. sensor_msgs/msg/JointState.
    #[arg(value_name = "TYPE")]
    pub r#type: String,
}

#[derive(Debug, Args)]
pub struct KeyArgs {
    /// ROS_DOMAIN_ID.
    #[arg(long, default_value_t = 0)]
    pub domain: u32,
    /// The topic; a relative name resolves in --namespace.
    #[arg(long)]
    pub topic: String,
    /// The message type, e.g. sensor_msgs/msg/JointState.
    #[arg(long = "type", value_name = "TYPE")]
    pub r#type: String,
    /// The namespace a relative topic name resolves in.
    #[arg(long, default_value = "/")]
    pub namespace: String,
}

// `sightline ros2 echo` (its help text is the variant's doc in `mod.rs`).
#[derive(Debug, Args)]
pub struct EchoArgs {
    /// The topic, e.g. /joint_states; a relative name resolves in --namespace.
    pub topic: String,
    /// ROS_DOMAIN_ID.
    #[arg(long, default_value_t = 0)]
    pub ros_domain: u32,
    /// The namespace a relative topic name resolves in.
    #[arg(long, default_value = "/")]
    pub namespace: String,
    /// Listen to this message type only (e.g. sensor_msgs/msg/JointState) [default: any type
    /// Sightline speaks, learnt from each sample's key].
    #[arg(long = "type", value_name = "TYPE")]
    pub r#type: Option<String>,
    /// Exit after this many messages.
    #[arg(long)]
    pub count: Option<u64>,
    /// Exit after this many seconds (exit status 1 if no message arrived by then).
    #[arg(long, value_name = "SECONDS")]
    pub timeout_s: Option<f64>,
    /// Print a sensor_msgs/msg/Image's data in full (a list of bytes) instead of its length.
    #[arg(long)]
    pub full: bool,
    #[command(flatten)]
    pub zenoh: ZenohArgs,
}

fn message_type(name: &str) -> Result<MessageType, CliError> {
    MessageType::from_name(name).map_err(CliError::usage)
}

fn read_stdin() -> Result<Vec<u8>, CliError> {
    let mut bytes = Vec::new();
    std::io::stdin()
        .lock()
        .read_to_end(&mut bytes)
        .context("reading stdin")
        .map_err(CliError::failure)?;
    Ok(bytes)
}

/// How a message is written as JSON.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Style {
    /// Indented, every field (`decode`).
    Pretty,
    /// One line; a sensor_msgs/msg/Image's `data` as its length unless `full_images`
    /// (`echo`).
    Line { full_images: bool },
}

/// A `sensor_msgs/msg/Image` with its pixels replaced by their count.
#[derive(Serialize)]
struct ImageSummary<'a> {
    header: &'a msg::Header,
    height: u32,
    width: u32,
    encoding: &'a str,
    is_bigendian: u8,
    step: u32,
    /// The length of `data` in bytes.
    data: usize,
}

fn write_json<T: Serialize>(message: &T, style: Style) -> Result<String, String> {
    let text = match style {
        Style::Pretty => serde_json::to_string_pretty(message),
        Style::Line { .. } => serde_json::to_string(message),
    };
    text.map_err(|e| format!("writing JSON: {e}"))
}

/// Decodes a payload of the visited type and writes it as JSON text.
struct TypedJson<'a> {
    payload: &'a [u8],
    style: Style,
}

impl TypeVisitor for TypedJson<'_> {
    type Output = Result<String, String>;
    fn visit<T: RosMessage>(self) -> Self::Output {
        let message: T = cdr::decode(self.payload).map_err(|e| e.to_string())?;
        write_json(&message, self.style)
    }
}

/// A CDR payload of `ty` as JSON text, written from the typed message so that its fields
/// come in `.msg` order (a `serde_json::Value` would sort them). The pixels of an image
/// summarised for a line are never turned into JSON numbers.
fn cdr_to_json_text(ty: MessageType, payload: &[u8], style: Style) -> Result<String, String> {
    match ty {
        MessageType::Image if style == (Style::Line { full_images: false }) => {
            let image: msg::Image = cdr::decode(payload).map_err(|e| e.to_string())?;
            let summary = ImageSummary {
                header: &image.header,
                height: image.height,
                width: image.width,
                encoding: &image.encoding,
                is_bigendian: image.is_bigendian,
                step: image.step,
                data: image.data.len(),
            };
            write_json(&summary, style)
        }
        _ => ty.visit(TypedJson { payload, style }),
    }
}

pub fn decode(args: DecodeArgs) -> Result<(), CliError> {
    let ty = message_type(&args.r#type)?;
    let payload = read_stdin()?;
    let text = cdr_to_json_text(ty, &payload, Style::Pretty).map_err(|e| {
        CliError::usage(anyhow!(
            "stdin ({} bytes) is not a {}: {e}",
            payload.len(),
            ty.name()
        ))
    })?;
    println!("{text}");
    Ok(())
}

pub fn encode(args: EncodeArgs) -> Result<(), CliError> {
    let ty = message_type(&args.r#type)?;
    let text = read_stdin()?;
    let json: Value = serde_json::from_slice(&text)
        .context("stdin is not JSON")
        .map_err(CliError::usage)?;
    let payload = ty
        .json_to_cdr(json)
        .with_context(|| format!("stdin is not a {}", ty.name()))
        .map_err(CliError::usage)?;
    let mut out = std::io::stdout().lock();
    out.write_all(&payload)
        .and_then(|()| out.flush())
        .context("writing stdout")
        .map_err(CliError::failure)
}

pub fn key(args: KeyArgs) -> Result<(), CliError> {
    let ty = message_type(&args.r#type)?;
    let topic = fully_qualified(&args.namespace, &args.topic).map_err(CliError::usage)?;
    println!("{}", topic_key(args.domain, &topic, ty));
    Ok(())
}

/// What one sample came to.
enum Echoed {
    Line(String),
    Bad(String),
}

/// A sample as its JSON line, or why it is not a message.
fn echo_line(sample: &Sample, topic: &str, full: bool) -> Echoed {
    let key = sample.key_expr().as_str();
    let Some(ty) = message_type_of_key(key) else {
        return Echoed::Bad(format!(
            "{key}: not a type Sightline speaks (unknown DDS type name or type hash)"
        ));
    };
    let attachment = match Attachment::of(sample) {
        Ok(a) => a,
        Err(e) => return Echoed::Bad(format!("{key}: {e}")),
    };
    let payload = sample.payload().to_bytes();
    let message = match cdr_to_json_text(ty, &payload, Style::Line { full_images: full }) {
        Ok(m) => m,
        Err(e) => return Echoed::Bad(format!("{key}: not a {}: {e}", ty.name())),
    };
    // Written by hand to keep the fields in this order; the strings are JSON-escaped.
    let quoted = |s: &str| Value::String(s.to_owned()).to_string();
    Echoed::Line(format!(
        "{{\"topic\":{},\"type\":{},\"sequence_number\":{},\"source_timestamp_ns\":{},\"message\":{message}}}",
        quoted(topic),
        quoted(ty.name()),
        attachment.sequence_number,
        attachment.source_timestamp_ns,
    ))
}

pub fn echo(args: EchoArgs) -> Result<(), CliError> {
    let topic = fully_qualified(&args.namespace, &args.topic).map_err(CliError::usage)?;
    let key = match &args.r#type {
        Some(name) => topic_key(args.ros_domain, &topic, message_type(name)?),
        None => topic_key_any_type(args.ros_domain, &topic),
    };
    if args.count == Some(0) {
        return Err(CliError::usage(anyhow!("--count 0: must be at least 1")));
    }
    let timeout = match args.timeout_s {
        Some(s) if s.is_finite() && s > 0.0 && s < 1e9 => Some(Duration::from_secs_f64(s)),
        Some(s) => {
            return Err(CliError::usage(anyhow!(
                "--timeout-s {s}: must be a positive number of seconds"
            )));
        }
        None => None,
    };
    let endpoints = DefaultEndpoints::spoke();
    args.zenoh.to_config(&endpoints).map_err(CliError::usage)?;
    let runtime = sightline_transport::process::runtime()
        .context("starting the runtime")
        .map_err(CliError::failure)?;
    runtime.block_on(async {
        let session = args
            .zenoh
            .open(&endpoints)
            .await
            .map_err(CliError::failure)?;
        let result = listen(&session, &key, &topic, &args, timeout).await;
        // Closing is best effort: the outcome is already decided.
        let _ = session.close().await;
        result
    })
}

async fn listen(
    session: &sightline_transport::zenoh::Session,
    key: &str,
    topic: &str,
    args: &EchoArgs,
    timeout: Option<Duration>,
) -> Result<(), CliError> {
    let subscriber = session
        .declare_subscriber(key.to_owned())
        .await
        .map_err(|e| CliError::failure(anyhow!("subscribing to {key}: {e}")))?;
    eprintln!("echo: listening on {key}");
    let deadline = timeout.map(|t| tokio::time::Instant::now() + t);
    let expired = async {
        match deadline {
            Some(at) => tokio::time::sleep_until(at).await,
            None => std::future::pending().await,
        }
    };
    tokio::pin!(expired);
    let shutdown = shutdown_signal();
    tokio::pin!(shutdown);
    let (mut printed, mut bad) = (0u64, 0u64);
    let mut timed_out = false;
    let mut out = std::io::stdout();
    while args.count.is_none_or(|n| printed < n) {
        let sample = tokio::select! {
            sample = subscriber.recv_async() => match sample {
                Ok(s) => s,
                Err(_) => break,
            },
            () = &mut expired => { timed_out = true; break; }
            _ = &mut shutdown => break,
        };
        match echo_line(&sample, topic, args.full) {
            Echoed::Line(line) => {
                writeln!(out, "{line}")
                    .and_then(|()| out.flush())
                    .context("writing stdout")
                    .map_err(CliError::failure)?;
                printed += 1;
            }
            Echoed::Bad(why) => {
                bad += 1;
                eprintln!("echo: bad sample {bad}: {why}");
            }
        }
    }
    eprintln!("echo: {printed} messages, {bad} bad samples");
    if timed_out && printed == 0 {
        return Err(CliError::failure(anyhow!(
            "no message on {key} within {} s",
            timeout.map_or(0.0, |t| t.as_secs_f64())
        )));
    }
    Ok(())
}
