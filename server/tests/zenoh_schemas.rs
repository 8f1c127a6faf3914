//! The JSON Schema of every Zenoh payload, as documented in `docs/zenoh-schemas.json`, is the one
//! the protocol crate defines: regenerate with `UPDATE_SCHEMAS=1 cargo test --test zenoh_schemas`.

use std::path::Path;

#[test]
fn the_documented_zenoh_schemas_are_the_protocol_crates() {
    let schemas: serde_json::Map<String, serde_json::Value> = mluas_protocol::streams::schemas()
        .into_iter()
        .map(|(name, schema)| (name, serde_json::to_value(schema).unwrap()))
        .collect();
    let doc = serde_json::json!({
        "$comment": "JSON Schema (2020-12 / OpenAPI 3.1 components) of the Zenoh payloads of mluas; keys in the README",
        "components": {"schemas": schemas},
    });
    let text = serde_json::to_string_pretty(&doc).unwrap() + "\n";
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../docs/zenoh-schemas.json");
    if std::env::var_os("UPDATE_SCHEMAS").is_some() {
        std::fs::write(&path, &text).unwrap();
    }
    let committed = std::fs::read_to_string(&path).unwrap_or_default();
    assert!(
        committed == text,
        "docs/zenoh-schemas.json is out of date: run UPDATE_SCHEMAS=1 cargo test --test zenoh_schemas"
    );
    for name in [
        "MavTelemetry",
        "ChainTelemetry",
        "PayloadTelemetry",
        "SimClock",
        "BusEvent",
        "ControlRequest",
        "ControlCommand",
    ] {
        let schema = &doc["components"]["schemas"][name];
        // An object, a tagged union, or (flattened headers) an allOf of those.
        assert!(
            schema["type"].is_string() || schema["oneOf"].is_array() || schema["allOf"].is_array(),
            "{name}: {schema}"
        );
    }
}
