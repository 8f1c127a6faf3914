//! The JSON Schema of a JSON channel, made from the protocol's own schema of its type (the one
//! `docs/zenoh-schemas.json` documents), as MCAP wants it: one self-contained document (JSON
//! Schema 2020-12), the types it refers to under `$defs`.

use serde_json::{Map, Value};
use utoipa::ToSchema;

/// The self-contained JSON Schema of `T`, as bytes.
pub fn of<T: ToSchema>() -> Vec<u8> {
    let mut deps = Vec::new();
    T::schemas(&mut deps);
    let mut root = serde_json::to_value(T::schema()).unwrap_or_default();
    let defs: Map<String, Value> = deps
        .into_iter()
        .map(|(name, schema)| (name, serde_json::to_value(schema).unwrap_or_default()))
        .collect();
    if let Value::Object(o) = &mut root {
        o.insert("$schema".into(), "https://json-schema.org/draft/2020-12/schema".into());
        o.insert("title".into(), T::name().into_owned().into());
        if !defs.is_empty() {
            o.insert("$defs".into(), Value::Object(defs));
        }
    }
    relocate_refs(&mut root);
    serde_json::to_vec(&root).unwrap_or_default()
}

/// `#/components/schemas/X` (OpenAPI's place) becomes `#/$defs/X`.
fn relocate_refs(v: &mut Value) {
    match v {
        Value::Object(o) => {
            for (k, child) in o.iter_mut() {
                if k == "$ref"
                    && let Value::String(r) = child
                    && let Some(name) = r.strip_prefix("#/components/schemas/")
                {
                    *r = format!("#/$defs/{name}");
                } else {
                    relocate_refs(child);
                }
            }
        }
        Value::Array(a) => a.iter_mut().for_each(relocate_refs),
        _ => {}
    }
}

#[cfg(test)]
mod tests {
    use mluas_protocol::streams::MavTelemetry;

    #[test]
    fn a_schema_is_self_contained() {
        let text = String::from_utf8(super::of::<MavTelemetry>()).unwrap();
        let v: serde_json::Value = serde_json::from_str(&text).unwrap();
        assert_eq!(v["title"], "MavTelemetry");
        assert!(!text.contains("#/components/"), "{text}");
        assert!(text.contains("#/$defs/Vec2"), "{text}");
        assert!(v["$defs"]["Vec2"]["properties"]["z"].is_object(), "{text}");
    }
}
