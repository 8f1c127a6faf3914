//! The lockstep messages in their compact binary form, version 1, beside their JSON: a fixed
//! little-endian layout that a controller reads with one `struct.unpack` or one copy, where the JSON
//! costs a parse of some ninety numbers each way (most of a fast controller's time). The layout,
//! field by field, is in `docs/reference/lockstep.md`; it is the same for every transport.
//!
//! Every message begins with an 8-byte header: [`MAGIC`] (`MLUA`), the version (1), the kind
//! ([`REQUEST`] or [`COMMAND`]), a flags byte (bit 0: a controller name follows) and the name's
//! length in bytes. Then the numbers (u64 and f64, little-endian), then the name, UTF-8. A payload
//! is binary when it begins with [`MAGIC`]; JSON never does, so one reader takes either
//! ([`is_binary`]). A message of another version, kind or length is refused, with the field named.

use crate::streams::{ControlCommand, ControlRequest, ReducedModel};

/// The first four bytes of every binary lockstep message.
pub const MAGIC: [u8; 4] = *b"MLUA";
/// The layout's version.
pub const VERSION: u8 = 1;
/// Kind byte of a [`ControlRequest`] (server → controller).
pub const REQUEST: u8 = 1;
/// Kind byte of a [`ControlCommand`] (controller → server).
pub const COMMAND: u8 = 2;
/// Flags bit: a controller name follows the numbers.
pub const NAMED: u8 = 1;
/// The header's length, bytes.
pub const HEADER: usize = 8;
/// A request's length without its name, bytes: the header, `seq` and `run` (u64), then 87 f64.
pub const REQUEST_LEN: usize = HEADER + 8 * (2 + 2 + 5 * 5 + 2 * 30);
/// A command's length without its name, bytes: the header, `seq` (u64), then `u` (5 f64).
pub const COMMAND_LEN: usize = HEADER + 8 * (1 + 5);

/// Whether `payload` is a binary lockstep message (else it is read as JSON).
pub fn is_binary(payload: &[u8]) -> bool {
    payload.starts_with(&MAGIC)
}

/// Why a binary message was refused: the field and the rule it breaks.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BinaryError {
    /// The field, as the layout names it.
    pub field: &'static str,
    /// The rule.
    pub rule: String,
}

impl std::fmt::Display for BinaryError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}: {}", self.field, self.rule)
    }
}

impl std::error::Error for BinaryError {}

fn refuse<T>(field: &'static str, rule: impl Into<String>) -> Result<T, BinaryError> {
    Err(BinaryError { field, rule: rule.into() })
}

fn header(out: &mut Vec<u8>, kind: u8, name: Option<&str>) {
    out.extend_from_slice(&MAGIC);
    let len = name.map_or(0, str::len);
    // A name longer than a byte can count is cut to 255 bytes (the server refuses over 64).
    out.extend_from_slice(&[VERSION, kind, if name.is_some() { NAMED } else { 0 }, len.min(255) as u8]);
}

fn name(out: &mut Vec<u8>, name: Option<&str>) {
    if let Some(n) = name {
        out.extend_from_slice(&n.as_bytes()[..n.len().min(255)]);
    }
}

fn floats(out: &mut Vec<u8>, v: &[f64]) {
    for x in v {
        out.extend_from_slice(&x.to_le_bytes());
    }
}

/// Appends `r` to `out`, in the layout of version 1.
pub fn write_request(r: &ControlRequest, out: &mut Vec<u8>) {
    header(out, REQUEST, r.controller.as_deref());
    out.extend_from_slice(&r.seq.to_le_bytes());
    out.extend_from_slice(&r.run.to_le_bytes());
    floats(out, &[r.sim_time, r.dt]);
    for v in [&r.q, &r.qd, &r.q_ref, &r.qd_ref, &r.qdd_ref] {
        floats(out, v);
    }
    for m in [&r.model, &r.model_ref] {
        floats(out, m.mass.as_flattened());
        floats(out, &m.bias);
    }
    name(out, r.controller.as_deref());
}

/// Appends `c` to `out`, in the layout of version 1.
pub fn write_command(c: &ControlCommand, out: &mut Vec<u8>) {
    header(out, COMMAND, c.controller.as_deref());
    out.extend_from_slice(&c.seq.to_le_bytes());
    floats(out, &c.u);
    name(out, c.controller.as_deref());
}

/// A message's body, read in order.
struct Reader<'a> {
    rest: &'a [u8],
}

impl Reader<'_> {
    fn word(&mut self) -> [u8; 8] {
        let (w, rest) = self.rest.split_first_chunk::<8>().expect("length checked");
        self.rest = rest;
        *w
    }
    fn u64(&mut self) -> u64 {
        u64::from_le_bytes(self.word())
    }
    fn f64(&mut self) -> f64 {
        f64::from_le_bytes(self.word())
    }
    fn five(&mut self) -> [f64; 5] {
        std::array::from_fn(|_| self.f64())
    }
    fn model(&mut self) -> ReducedModel {
        ReducedModel { mass: std::array::from_fn(|_| self.five()), bias: self.five() }
    }
}

/// The header of `b`, checked for `kind` and a total length of `len` plus the name: the body
/// (the numbers) and the name.
fn open(b: &[u8], kind: u8, len: usize) -> Result<(Reader<'_>, Option<String>), BinaryError> {
    if !is_binary(b) {
        return refuse("magic", "must be the bytes MLUA");
    }
    if b.len() < HEADER {
        return refuse("length", format!("must be at least {HEADER} bytes (got {})", b.len()));
    }
    let (version, got_kind, flags, name_len) = (b[4], b[5], b[6], usize::from(b[7]));
    if version != VERSION {
        return refuse("version", format!("must be {VERSION} (got {version})"));
    }
    if got_kind != kind {
        return refuse("kind", format!("must be {kind} (got {got_kind})"));
    }
    if flags & !NAMED != 0 {
        return refuse("flags", format!("only bit 0 may be set (got {flags:#04x})"));
    }
    if flags & NAMED == 0 && name_len != 0 {
        return refuse("name_len", "must be 0 when no controller name follows (flags bit 0 clear)");
    }
    if b.len() != len + name_len {
        return refuse(
            "length",
            format!("must be {} bytes with this name length (got {})", len + name_len, b.len()),
        );
    }
    let name = match flags & NAMED {
        0 => None,
        _ => match std::str::from_utf8(&b[len..]) {
            Ok(n) => Some(n.to_owned()),
            Err(_) => return refuse("controller", "must be UTF-8"),
        },
    };
    Ok((Reader { rest: &b[HEADER..len] }, name))
}

/// Reads a request written by [`write_request`].
pub fn read_request(b: &[u8]) -> Result<ControlRequest, BinaryError> {
    let (mut r, controller) = open(b, REQUEST, REQUEST_LEN)?;
    Ok(ControlRequest {
        seq: r.u64(),
        run: r.u64(),
        sim_time: r.f64(),
        dt: r.f64(),
        q: r.five(),
        qd: r.five(),
        q_ref: r.five(),
        qd_ref: r.five(),
        qdd_ref: r.five(),
        model: r.model(),
        model_ref: r.model(),
        controller,
    })
}

/// Reads a command written by [`write_command`] (or by any controller, from the documented layout).
pub fn read_command(b: &[u8]) -> Result<ControlCommand, BinaryError> {
    let (mut r, controller) = open(b, COMMAND, COMMAND_LEN)?;
    Ok(ControlCommand { seq: r.u64(), u: r.five(), controller })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn request(controller: Option<&str>) -> ControlRequest {
        let mut k = 0.0;
        let mut next = || {
            k += 1.0;
            k * 0.1 - 3.0
        };
        let mut five = || std::array::from_fn(|_| next());
        let (q, qd, q_ref, qd_ref, qdd_ref) = (five(), five(), five(), five(), five());
        let model = ReducedModel { mass: std::array::from_fn(|_| five()), bias: five() };
        let model_ref = ReducedModel { mass: std::array::from_fn(|_| five()), bias: five() };
        ControlRequest {
            seq: u64::MAX - 1,
            run: 7,
            sim_time: 12.345,
            dt: 1e-3,
            q,
            qd,
            q_ref,
            qd_ref,
            qdd_ref,
            model,
            model_ref,
            controller: controller.map(Into::into),
        }
    }

    #[test]
    fn requests_and_commands_come_back_bit_for_bit_named_or_not() {
        for who in [None, Some(""), Some("pilot-β")] {
            let r = request(who);
            let mut b = Vec::new();
            write_request(&r, &mut b);
            assert_eq!(b.len(), REQUEST_LEN + who.map_or(0, str::len));
            assert_eq!(read_request(&b), Ok(r.clone()));
            let c = ControlCommand {
                seq: 3,
                u: [1.5, -0.0, f64::MIN_POSITIVE, 4e300, -5.0],
                controller: r.controller,
            };
            b.clear();
            write_command(&c, &mut b);
            assert_eq!(b.len(), COMMAND_LEN + who.map_or(0, str::len));
            assert_eq!(read_command(&b), Ok(c));
        }
    }

    #[test]
    fn the_layout_is_the_documented_one() {
        let c = ControlCommand { seq: 0x0102, u: [1.0, 2.0, 3.0, 4.0, 5.0], controller: Some("ab".into()) };
        let mut b = Vec::new();
        write_command(&c, &mut b);
        assert_eq!(&b[..8], b"MLUA\x01\x02\x01\x02", "magic, version, kind, flags, name length");
        assert_eq!(&b[8..16], &0x0102u64.to_le_bytes());
        assert_eq!(&b[16..24], &1.0f64.to_le_bytes());
        assert_eq!(&b[48..56], &5.0f64.to_le_bytes());
        assert_eq!(&b[56..], b"ab");
        let mut b = Vec::new();
        write_request(&request(None), &mut b);
        assert_eq!(&b[..8], b"MLUA\x01\x01\x00\x00");
        assert_eq!(&b[24..32], &12.345f64.to_le_bytes(), "sim_time after seq and run");
        assert_eq!(b.len(), 720);
    }

    #[test]
    fn a_malformed_message_is_refused_with_its_field_named() {
        let mut good = Vec::new();
        write_command(&ControlCommand { seq: 1, u: [0.0; 5], controller: Some("ab".into()) }, &mut good);
        let with = |k: usize, v: u8| {
            let mut b = good.clone();
            b[k] = v;
            b
        };
        let field = |b: &[u8]| read_command(b).unwrap_err().field;
        assert_eq!(field(b"{\"seq\": 1}"), "magic");
        assert_eq!(field(b"MLUA"), "length");
        assert_eq!(field(&with(4, 2)), "version");
        assert_eq!(field(&with(5, REQUEST)), "kind");
        assert_eq!(field(&with(6, 0x81)), "flags");
        assert_eq!(field(&with(6, 0)), "name_len");
        assert_eq!(field(&with(7, 3)), "length");
        assert_eq!(field(&good[..good.len() - 1]), "length");
        assert_eq!(field(&with(57, 0xff)), "controller");
        let mut long = good.clone();
        long.push(b'c');
        assert_eq!(field(&long), "length", "a byte more than the name length says");
        assert_eq!(read_request(&good).unwrap_err().field, "kind", "a command is not a request");
    }
}
