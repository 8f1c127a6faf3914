//! What the example lockstep controllers share: the paper's PD law with model feed-forward (§V),
//! u = −K_P e − K_V ė + M(q^d) q̈^d + C q̇^d + G(q^d), in the server's order of operations, so
//! that with these gains an external run equals the built-in `pd` one; and the encoding they
//! speak, JSON or the binary layout (`mluas_protocol::binary`).

use mluas_protocol::binary;
use mluas_protocol::streams::{ControlCommand, ControlRequest};

/// K_P, the built-in `pd` controller's default gains.
const KP: [f64; 5] = [25.02, 25.02, 5.92, 6.14, 5.92];
/// K_V, the same.
const KV: [f64; 5] = [16.68, 16.68, 3.945, 4.095, 3.945];

/// u for request `r`, from the reduced model at the reference (`model_ref`).
pub fn pd(r: &ControlRequest) -> [f64; 5] {
    core::array::from_fn(|i| {
        let ff = (0..5).fold(0.0, |acc, j| acc + r.model_ref.mass[i][j] * r.qdd_ref[j]);
        -KP[i] * (r.q[i] - r.q_ref[i]) - KV[i] * (r.qd[i] - r.qd_ref[i]) + ff + r.model_ref.bias[i]
    })
}

/// The encoding a controller reads and answers in (`json` or `binary`, as its last argument).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Wire {
    /// The messages' JSON.
    Json,
    /// Their binary layout, version 1.
    Binary,
}

impl Wire {
    /// The encoding named `arg` (none: JSON).
    pub fn named(arg: Option<&str>) -> anyhow::Result<Self> {
        match arg {
            None | Some("json") => Ok(Self::Json),
            Some("binary") => Ok(Self::Binary),
            Some(other) => anyhow::bail!("encoding: must be json or binary (got {other})"),
        }
    }

    /// A request in this encoding (none if it is not one).
    pub fn read(self, payload: &[u8]) -> Option<ControlRequest> {
        match self {
            Self::Json => serde_json::from_slice(payload).ok(),
            Self::Binary => binary::read_request(payload).ok(),
        }
    }

    /// `cmd` in this encoding, into `out` (emptied first).
    pub fn write(self, cmd: &ControlCommand, out: &mut Vec<u8>) {
        out.clear();
        match self {
            // Serialising plain numbers and a string into a Vec cannot fail.
            Self::Json => drop(serde_json::to_writer(&mut *out, cmd)),
            Self::Binary => binary::write_command(cmd, out),
        }
    }
}
