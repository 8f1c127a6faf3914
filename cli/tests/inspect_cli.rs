//! The `inspect` command as a user runs it: JSON in on a file or stdin, JSON out, clear errors.

use std::io::Write;
use std::process::{Command, Output, Stdio};

use serde_json::{Value, json};

fn run_stdin(input: &str) -> Output {
    let mut child = Command::new(env!("CARGO_BIN_EXE_mluas-server"))
        .args(["inspect", "--state", "-"])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    child.stdin.take().unwrap().write_all(input.as_bytes()).unwrap();
    child.wait_with_output().unwrap()
}

fn zeros(n: usize) -> Value {
    json!(vec![0.0; n])
}

fn hover_request() -> Value {
    json!({
        "q": [0.0, 5.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        "qdot": zeros(8),
        // True hover thrusts with all payloads (ERRATA §8): g(m_r + m_l/2 + m_p/2) at the ends,
        // the rest shared so that the link-2 moment of the unequal payloads balances.
        "thrust": [8.0442, 10.0062, 10.4967, 8.5347],
        "rotor_attitude": zeros(4)
    })
}

#[test]
fn reports_every_documented_field_with_the_right_shapes() {
    let out = run_stdin(&hover_request().to_string());
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    let len = |k: &str| v[k].as_array().unwrap().len();
    assert_eq!(len("mass_matrix"), 8);
    assert!(v["mass_matrix"].as_array().unwrap().iter().all(|r| r.as_array().unwrap().len() == 8));
    for k in ["bias", "thrust_force", "friction_force", "accel"] {
        assert_eq!(len(k), 8, "{k}");
    }
    assert_eq!(v["reduced"]["mass_matrix"].as_array().unwrap().len(), 5);
    assert_eq!(v["reduced"]["bias"].as_array().unwrap().len(), 5);
    assert_eq!(v["positions"]["rotors"].as_array().unwrap().len(), 4);
    // Rotor 1 at x = −1.5 m, z = 5; payload 2 hangs 0.5 m below the chain centre.
    assert!((v["positions"]["rotors"][0][0].as_f64().unwrap() + 1.5).abs() < 1e-12);
    assert!((v["positions"]["payloads"][1][1].as_f64().unwrap() - 4.5).abs() < 1e-12);
    // Rotors and links (2.78 kg) at 5 m, payloads (1.0 kg) 0.5 m lower: U = g(2.78·5 + 1.0·4.5).
    let u = v["energy"]["potential"].as_f64().unwrap();
    assert!((u - 9.81 * (2.78 * 5.0 + 1.0 * 4.5)).abs() < 1e-9, "U = {u}");
    assert_eq!(v["energy"]["kinetic"].as_f64().unwrap(), 0.0);
    let accel: Vec<f64> = v["accel"].as_array().unwrap().iter().map(|a| a.as_f64().unwrap()).collect();
    assert!(accel.iter().all(|a| a.abs() < 1e-12), "{accel:?}");
}

#[test]
fn params_override_table_one() {
    let mut req = hover_request();
    req["params"] = json!({"m_r": 1.0, "gamma2": 0.5});
    req["qdot"] = json!([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0]);
    let out = run_stdin(&req.to_string());
    assert!(out.status.success());
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert!((v["mass_matrix"][0][0].as_f64().unwrap() - (4.0 + 0.3 + 1.0)).abs() < 1e-12);
    // Friction −γ_2(β̇_2 − Θ̇_2) on β_2 with γ_2 = 0.5 and β̇_2 = 1.
    assert!((v["friction_force"][6].as_f64().unwrap() + 0.5).abs() < 1e-12);
    assert!((v["friction_force"][3].as_f64().unwrap() - 0.5).abs() < 1e-12);
}

#[test]
fn reads_a_file_too() {
    let path = std::env::temp_dir().join(format!("mluas-inspect-{}.json", std::process::id()));
    std::fs::write(&path, hover_request().to_string()).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_mluas-server"))
        .args(["inspect", "--state"])
        .arg(&path)
        .output()
        .unwrap();
    std::fs::remove_file(&path).unwrap();
    assert!(out.status.success());
    assert!(serde_json::from_slice::<Value>(&out.stdout).unwrap()["accel"].is_array());
}

#[test]
fn bad_input_exits_non_zero_and_names_the_problem() {
    let cases: [(Value, &str); 5] = [
        (
            json!({"q": zeros(7), "qdot": zeros(8), "thrust": zeros(4), "rotor_attitude": zeros(4)}),
            "length 7",
        ),
        (
            json!({"q": zeros(8), "qdot": zeros(8), "thrust": zeros(4), "rotor_attitude": zeros(4), "extra": 1}),
            "unknown field `extra`",
        ),
        (
            json!({"q": zeros(8), "qdot": zeros(8), "thrust": zeros(4), "rotor_attitude": zeros(4),
                   "params": {"m_q": 1.0}}),
            "params.m_q: unknown parameter",
        ),
        (
            json!({"q": zeros(8), "qdot": zeros(8), "thrust": zeros(4), "rotor_attitude": zeros(4),
                   "params": {"l_p2": -1.0}}),
            "params.l_p2: must be positive",
        ),
        (json!({"q": zeros(8), "qdot": zeros(8), "thrust": zeros(4)}), "missing field `rotor_attitude`"),
    ];
    for (input, message) in cases {
        let out = run_stdin(&input.to_string());
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{input}");
        assert!(err.contains(message), "expected {message:?} in {err:?}");
        assert!(out.stdout.is_empty());
    }
    // A number too large for f64 is not finite: serde_json refuses it, and so do we.
    let out = run_stdin(
        r#"{"q":[1e999,0,0,0,0,0,0,0],"qdot":[0,0,0,0,0,0,0,0],"thrust":[0,0,0,0],"rotor_attitude":[0,0,0,0]}"#,
    );
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("number out of range"));
    let out = run_stdin("not json");
    assert_eq!(out.status.code(), Some(2));
}
