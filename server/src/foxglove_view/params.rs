//! The live view's parameters (Foxglove's Parameters panel): the mission and the time scale, which
//! a client may set under the access model, and read-only facts of the run. Setting one changes
//! the sim exactly as the HTTP API would ([`Setting`]); a refused value is answered with the value
//! still in force and an error status giving the rule.
//!
//! **Access.** When the server has a token (`http.api_token`: always in protected access), a
//! client changes nothing until it has set `/access/token` to it; then that connection may (the
//! Foxglove protocol has no headers, so the token goes as a parameter, and is never sent back).

use std::collections::VecDeque;
use std::sync::{Arc, Mutex};

use foxglove::websocket::{
    AnyClient, ClientId, GetParametersResponder, Parameter, ParameterHandler, ParameterValue,
    SetParametersResponder,
};
use mluas_protocol::ObjectLocation;
use mluas_protocol::state::State;

use super::Live;
use crate::realtime::{Handle, Setting};

/// Connections authorised at most (the oldest forgotten first; `foxglove.max_clients` is at most
/// 256).
const AUTHORISED: usize = 256;
/// The parameter a client authorises its connection with.
pub const TOKEN: &str = "/access/token";

/// One parameter.
struct Param {
    name: &'static str,
    get: fn(&State, &Access) -> ParameterValue,
    /// `None`: read-only.
    set: Option<fn(&State, f64) -> Setting>,
}

fn number(v: f64) -> ParameterValue {
    ParameterValue::Float64(v)
}

/// Every parameter but the token, in the panel's order.
const PARAMS: [Param; 9] = [
    Param {
        name: "/mission/object_x",
        get: |s, _| number(s.mission.object.x),
        set: Some(|s, v| {
            Setting::mission(|r| r.object = Some(ObjectLocation { x: v, z: s.mission.object.z }))
        }),
    },
    Param {
        name: "/mission/object_z",
        get: |s, _| number(s.mission.object.z),
        set: Some(|s, v| {
            Setting::mission(|r| r.object = Some(ObjectLocation { x: s.mission.object.x, z: v }))
        }),
    },
    Param {
        name: "/mission/cruise_speed",
        get: |s, _| number(s.mission.cruise_speed),
        set: Some(|_, v| Setting::mission(|r| r.cruise_speed = Some(v))),
    },
    Param {
        name: "/mission/altitude",
        get: |s, _| number(s.mission.altitude),
        set: Some(|_, v| Setting::mission(|r| r.altitude = Some(v))),
    },
    Param {
        name: "/mission/dip_duration",
        get: |s, _| number(s.mission.dip_duration),
        set: Some(|_, v| Setting::mission(|r| r.dip_duration = Some(v))),
    },
    Param {
        name: "/sim/time_scale",
        get: |s, _| number(s.clock.time_scale),
        set: Some(|_, v| Setting::TimeScale(v)),
    },
    Param { name: "/sim/run", get: |s, _| ParameterValue::Integer(s.run as i64), set: None },
    Param { name: "/sim/phase", get: |s, _| ParameterValue::String(s.phase.name().into()), set: None },
    Param {
        name: "/access/mode",
        get: |_, a| ParameterValue::String(if a.protected { "protected" } else { "open" }.into()),
        set: None,
    },
];

/// Who may change the sim from the live view.
#[derive(Debug, Clone, Copy)]
pub struct Access {
    /// Protected access (shown as `/access/mode`).
    pub protected: bool,
    /// SHA-256 of the server's token (`None`: anyone may change the sim).
    pub token: Option<[u8; 32]>,
}

/// The parameter handler (cheap to clone).
#[derive(Clone)]
pub struct Parameters(Arc<Inner>);

struct Inner {
    handle: Handle,
    access: Access,
    live: Arc<Live>,
    runtime: tokio::runtime::Handle,
    /// Connections that gave the token, newest last.
    authorised: Mutex<VecDeque<ClientId>>,
}

impl Parameters {
    /// The parameters of the loop of `handle`, under `access`; what they change is published on
    /// `live`'s server; a set is applied on `runtime`.
    pub fn new(handle: Handle, access: Access, live: Arc<Live>, runtime: tokio::runtime::Handle) -> Self {
        Self(Arc::new(Inner { handle, access, live, runtime, authorised: Mutex::default() }))
    }

    /// Every parameter's value now.
    pub fn values(&self) -> Vec<Parameter> {
        self.0.values()
    }
}

impl Inner {
    /// Every parameter's value now (the token's as an empty string: settable, never shown).
    fn values(&self) -> Vec<Parameter> {
        let s = self.handle.snapshot().to_state();
        let mut out: Vec<Parameter> = PARAMS
            .iter()
            .map(|p| Parameter { value: Some((p.get)(&s, &self.access)), ..Parameter::empty(p.name) })
            .collect();
        if self.access.token.is_some() {
            out.push(Parameter::string(TOKEN, ""));
        }
        out
    }

    fn value(&self, name: &str) -> Option<Parameter> {
        self.values().into_iter().find(|p| p.name == name)
    }

    fn authorised(&self, client: ClientId) -> bool {
        self.access.token.is_none() || self.authorised.lock().is_ok_and(|a| a.contains(&client))
    }

    /// `/access/token` set to `given` by `client`.
    fn authorise(&self, client: &AnyClient, given: Option<&ParameterValue>) {
        let Some(want) = self.access.token else {
            return client
                .send_info(format!("{TOKEN}: this server has no token; anyone may change the simulation"));
        };
        let ok =
            matches!(given, Some(ParameterValue::String(t)) if crate::http::token_matches(t.trim(), &want));
        if !ok {
            return client
                .send_error(format!("{TOKEN}: not this server's token (the one `http.api_token` holds)"));
        }
        if let Ok(mut a) = self.authorised.lock() {
            if a.len() == AUTHORISED {
                a.pop_front();
            }
            a.push_back(client.id());
        }
        client.send_info("authorised: this connection may change the simulation");
    }

    /// Sets parameter `p` for `client`: `Err` is what to tell it.
    async fn set(&self, client: &AnyClient, p: &Parameter) -> Result<(), String> {
        if p.name == TOKEN {
            self.authorise(client, p.value.as_ref());
            return Ok(());
        }
        let Some(param) = PARAMS.iter().find(|q| q.name == p.name) else {
            return Err(format!("{}: no such parameter", p.name));
        };
        let Some(set) = param.set else { return Err(format!("{}: read-only", p.name)) };
        if !self.authorised(client.id()) {
            return Err(format!(
                "{}: changing the simulation needs the server's token: set {TOKEN} to it first",
                p.name
            ));
        }
        let v = match p.value {
            Some(ParameterValue::Float64(v)) if v.is_finite() => v,
            Some(ParameterValue::Integer(i)) => i as f64,
            _ => return Err(format!("{}: must be a finite number", p.name)),
        };
        let s = self.handle.snapshot().to_state();
        self.handle.apply(p.name.as_str(), set(&s, v)).await
    }
}

impl ParameterHandler for Parameters {
    fn get(
        &self,
        _client: AnyClient,
        names: Vec<String>,
        _id: Option<String>,
        responder: GetParametersResponder,
    ) {
        let all = self.0.values();
        let wanted = if names.is_empty() {
            all
        } else {
            all.into_iter().filter(|p| names.contains(&p.name)).collect()
        };
        responder.respond(wanted);
    }

    fn set(
        &self,
        client: AnyClient,
        parameters: Vec<Parameter>,
        _id: Option<String>,
        responder: SetParametersResponder,
    ) {
        let this = self.0.clone();
        self.0.runtime.spawn(async move {
            let mut now = Vec::with_capacity(parameters.len());
            for p in parameters.iter().take(PARAMS.len() + 1) {
                if let Err(rule) = this.set(&client, p).await {
                    this.live.refused();
                    client.send_error(rule);
                }
                now.extend(this.value(&p.name));
            }
            responder.respond(now.clone());
            this.live.publish_parameters(now);
        });
    }
}
