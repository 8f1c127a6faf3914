//! Serde types that cross mluas's wire. Every interface (the `inspect` command now; HTTP, MAVLink
//! bridges and Zenoh later) speaks these types, so clients can reuse them instead of re-declaring.

pub mod inspect;
