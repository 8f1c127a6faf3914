//! `convert FILE.tlog FILE.mcap`: any MAVLink telemetry log (this server's, a PX4 or ArduPilot
//! ground station's) as MCAP. A tlog is a sequence of records, each a big-endian u64 Unix time in
//! µs and one MAVLink frame (v1 or v2, signed or not), as MAVProxy, QGroundControl and pymavlink
//! write it. Each frame is decoded in the ArduPilot dialect (a superset of common, which PX4 uses)
//! and logged as JSON on `/mavlink/{system id}/{MESSAGE}` at its record's time: the header
//! (system, component, sequence) and the message's fields as the `mavlink` crate names them, with a
//! JSON Schema of that message's fields (inferred from its first decoded instance: a message type's
//! fields are always the same). A frame the dialect cannot decode (a message it does not know, an
//! enum value it does not know, a wrong checksum) is counted and skipped; bytes that are not a
//! record are skipped one at a time until one is.

use std::collections::BTreeMap;
use std::path::Path;
use std::sync::Arc;

use ::mavlink::dialects::ardupilotmega::MavMessage;
use ::mavlink::{MavHeader, MavlinkReader, Message};
use foxglove::{
    Context, FoxgloveError, McapCompression, McapWriteOptions, McapWriter, PartialMetadata, RawChannel,
    Schema,
};
use serde_json::{Value, json};

use crate::file::RecordError;

/// Bytes of a record's time.
const STAMP: usize = 8;
/// Frame length from its first bytes (`None`: not a frame's start, or too short to tell).
fn frame_len(b: &[u8]) -> Option<usize> {
    match (b.first()?, b.get(1)?) {
        (0xFD, &len) => {
            let signed = b.get(2)? & ::mavlink::consts::v2::IFLAG_SIGNED != 0;
            Some(10 + usize::from(len) + 2 + if signed { ::mavlink::consts::v2::SIGNATURE_SIZE } else { 0 })
        }
        (0xFE, &len) => Some(6 + usize::from(len) + 2),
        _ => None,
    }
}

/// What a conversion found.
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq)]
pub struct Converted {
    /// Messages decoded and written.
    pub messages: u64,
    /// Frames whose message the dialect does not know, or whose checksum is wrong, or whose topic
    /// would pass [`MAX_TOPICS`].
    pub undecoded: u64,
    /// Bytes skipped that were not a record.
    pub skipped: u64,
    /// Topics written.
    pub topics: usize,
}

/// The JSON Schema of `v`'s shape: its fields and their JSON types.
fn schema_of(v: &Value) -> Value {
    match v {
        Value::Null => json!({"type": "null"}),
        Value::Bool(_) => json!({"type": "boolean"}),
        Value::Number(_) => json!({"type": "number"}),
        Value::String(_) => json!({"type": "string"}),
        Value::Array(a) => match a.first() {
            Some(first) => json!({"type": "array", "items": schema_of(first)}),
            None => json!({"type": "array"}),
        },
        Value::Object(o) => {
            let props: serde_json::Map<String, Value> =
                o.iter().map(|(k, v)| (k.clone(), schema_of(v))).collect();
            json!({"type": "object", "properties": props, "required": o.keys().collect::<Vec<_>>()})
        }
    }
}

/// The message of one frame, with its header, as JSON.
fn message_json(h: &MavHeader, m: &MavMessage) -> Value {
    json!({
        "header": {
            "system_id": h.system_id,
            "component_id": h.component_id,
            "sequence": h.sequence,
            "message_id": m.message_id(),
        },
        "message": m,
    })
}

/// Topics on one context at most: a frame that would open one more is counted, not logged (a
/// peer may claim any of 255 system ids and send any message).
pub const MAX_TOPICS: usize = 1024;

/// What became of one frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Logged {
    /// Decoded and logged.
    Message,
    /// Not decoded (a message or enum value the dialect does not know, a wrong checksum), or its
    /// topic would pass [`MAX_TOPICS`].
    Undecoded,
}

/// The `/mavlink/{system id}/{MESSAGE}` topics of the frames logged so far, on one context:
/// `convert`'s, and a served recording's frames sent and received.
pub struct MavlinkTopics {
    ctx: Arc<Context>,
    channels: BTreeMap<String, Arc<RawChannel>>,
    buf: Vec<u8>,
}

impl MavlinkTopics {
    /// No topics yet, on `ctx`.
    pub fn new(ctx: &Arc<Context>) -> Self {
        Self { ctx: ctx.clone(), channels: BTreeMap::new(), buf: Vec::with_capacity(1024) }
    }

    /// Topics opened so far.
    pub fn len(&self) -> usize {
        self.channels.len()
    }

    /// Whether no topic is open yet.
    pub fn is_empty(&self) -> bool {
        self.channels.is_empty()
    }

    /// Decodes the one frame `frame` and logs it at log time `ns` on its message's topic (opened
    /// with its schema on first use).
    pub fn log(&mut self, frame: &[u8], ns: u64) -> Result<Logged, FoxgloveError> {
        let Ok((header, msg)) = MavlinkReader::new(frame).read_any_message::<MavMessage>() else {
            return Ok(Logged::Undecoded);
        };
        let value = message_json(&header, &msg);
        let topic = format!("/mavlink/{}/{}", header.system_id, msg.message_name());
        let channel = match self.channels.get(&topic) {
            Some(c) => c.clone(),
            None if self.channels.len() >= MAX_TOPICS => return Ok(Logged::Undecoded),
            None => {
                let title = format!("mavlink.{}", msg.message_name());
                let mut schema = schema_of(&value);
                schema["title"] = Value::String(title.clone());
                let text = serde_json::to_vec(&schema).unwrap_or_default();
                let c = self
                    .ctx
                    .channel_builder(topic.clone())
                    .message_encoding("json")
                    .schema(Schema::new(title, "jsonschema", text))
                    .build_raw()?;
                self.channels.insert(topic, c.clone());
                c
            }
        };
        self.buf.clear();
        if serde_json::to_writer(&mut self.buf, &value).is_err() {
            return Ok(Logged::Undecoded);
        }
        channel.log_with_meta(&self.buf, PartialMetadata::with_log_time(ns));
        Ok(Logged::Message)
    }
}

/// Converts the tlog at `input` into a new MCAP file at `output` (replacing one there).
pub fn convert_tlog(input: &Path, output: &Path) -> Result<Converted, RecordError> {
    let io = |path: &Path| {
        let path = path.display().to_string();
        move |error| RecordError::Io { path: path.clone(), error }
    };
    let bytes = std::fs::read(input).map_err(io(input))?;
    let file = std::fs::File::create(output).map_err(io(output))?;
    let name = output.display().to_string();
    let mcap = |error: FoxgloveError| RecordError::Mcap { path: name.clone(), error };
    let ctx = Context::new();
    let options = McapWriteOptions::new().compression(Some(McapCompression::Zstd)).compression_level(1);
    let writer = McapWriter::with_options(options)
        .context(&ctx)
        .create(std::io::BufWriter::new(file))
        .map_err(mcap)?;
    let mut topics = MavlinkTopics::new(&ctx);
    let mut out = Converted::default();
    let mut at = 0;
    while at + STAMP < bytes.len() {
        let rest = &bytes[at + STAMP..];
        let Some(len) = frame_len(rest).filter(|&n| n <= rest.len()) else {
            at += 1;
            out.skipped += 1;
            continue;
        };
        let stamp = u64::from_be_bytes(bytes[at..at + STAMP].try_into().unwrap_or_default());
        at += STAMP + len;
        match topics.log(&rest[..len], stamp.saturating_mul(1000)).map_err(mcap)? {
            Logged::Message => out.messages += 1,
            Logged::Undecoded => out.undecoded += 1,
        }
    }
    out.skipped += (bytes.len() - at.min(bytes.len())) as u64;
    out.topics = topics.len();
    writer.close().map(drop).map_err(mcap)?;
    Ok(out)
}

#[cfg(test)]
mod tests {
    use ::mavlink::dialects::ardupilotmega as apm;

    use super::*;

    fn frame(system_id: u8, msg: &MavMessage) -> Vec<u8> {
        let mut out = Vec::new();
        let header = MavHeader { system_id: system_id.into(), component_id: 1, sequence: 0 };
        ::mavlink::write_v2_msg(&mut out, header, msg).expect("a frame");
        out
    }

    #[test]
    fn topics_stop_at_their_bound_and_the_open_ones_go_on() {
        let mut topics = MavlinkTopics::new(&Context::new());
        let kinds = [
            MavMessage::HEARTBEAT(apm::HEARTBEAT_DATA::default()),
            MavMessage::SYS_STATUS(apm::SYS_STATUS_DATA::default()),
            MavMessage::ATTITUDE(apm::ATTITUDE_DATA::default()),
            MavMessage::VFR_HUD(apm::VFR_HUD_DATA::default()),
            MavMessage::GLOBAL_POSITION_INT(apm::GLOBAL_POSITION_INT_DATA::default()),
        ];
        let mut logged = 0;
        for sys in 1..=255u8 {
            for m in &kinds {
                logged += usize::from(topics.log(&frame(sys, m), 0).unwrap() == Logged::Message);
            }
        }
        assert_eq!((logged, topics.len()), (MAX_TOPICS, MAX_TOPICS));
        assert_eq!(topics.log(&frame(1, &kinds[0]), 1).unwrap(), Logged::Message, "an open topic");
        assert_eq!(topics.log(&frame(255, &kinds[4]), 1).unwrap(), Logged::Undecoded, "past the bound");
        assert_eq!(topics.log(&[0xFD, 1, 2, 3], 1).unwrap(), Logged::Undecoded, "not a frame");
    }
}
