//! A campaign's results: one [`Row`] per run, appended to `rows.jsonl` as runs finish (the record
//! a resumed or merged campaign reads), and written out whole as `results.csv` and
//! `results.parquet` (columns that pandas, polars and DuckDB read directly).

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufRead, BufReader, Write};
use std::path::Path;
use std::sync::Arc;

use mluas_sim::run::Summary;
use mluas_sim::simulation::Event;
use parquet::basic::{ConvertedType, Repetition, Type as PhysicalType};
use parquet::data_type::{ByteArray, ByteArrayType, DoubleType, Int64Type};
use parquet::file::properties::WriterProperties;
use parquet::file::writer::SerializedFileWriter;
use parquet::schema::types::{Type, TypePtr};
use serde::{Deserialize, Serialize};
use serde_json::Value;

/// The record of the runs done, one JSON row per line.
pub const ROWS: &str = "rows.jsonl";

/// One run of a campaign.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Row {
    /// Its index in the campaign.
    pub index: u64,
    /// Its own seed.
    pub seed: u64,
    /// Each varied parameter's value, by path.
    pub values: BTreeMap<String, Value>,
    /// The controller that flew.
    pub controller: String,
    /// `completed`, `diverged`, `hit_ground`, `thrust_saturated`, or `invalid` (the drawn values
    /// made a scenario that does not validate).
    pub exit: String,
    /// Why, when it did not complete (the divergence, the body on the ground, the rule broken).
    pub exit_reason: String,
    /// When the run ended, s.
    pub exit_time: f64,
    /// Objects picked, and missed.
    pub picks: u64,
    /// Objects missed.
    pub misses: u64,
    /// Objects not picked by the end: missed, or never swooped for.
    #[serde(default)]
    pub unpicked: u64,
    /// Largest hook-to-object distance over the objects, m: at the pick, or the closest a
    /// missing hook came (0 when no object was there to pick).
    #[serde(default)]
    pub max_miss_distance: f64,
    /// Largest hook speed relative to its object at a pick, or at a contact too fast to close,
    /// m/s.
    #[serde(default)]
    pub max_relative_speed: f64,
    /// Swoops aborted because the intercept a target estimate implied could not be flown.
    #[serde(default)]
    pub intercept_aborts: u64,
    /// RMS of e_x and e_z over the swoop, m.
    pub swoop_rms_x: f64,
    /// RMS of e_z over the swoop, m.
    pub swoop_rms_z: f64,
    /// Largest |e_x| over the swoop, m.
    pub swoop_max_x: f64,
    /// Largest |e_z| over the swoop, m.
    pub swoop_max_z: f64,
    /// RMS of e_z over the stabilise phase, m.
    pub stabilise_rms_z: f64,
    /// Largest |e_z| after the first pick, m.
    pub max_z_error_after_first_pick: f64,
    /// Largest payload swing |β_j| over the hooks, rad.
    pub max_payload_swing: f64,
    /// Steps at a thrust limit, all MAVs.
    pub saturated_steps: u64,
    /// Control ticks with a singular allocation.
    pub singular_allocations: u64,
    /// Physics steps taken.
    pub steps: u64,
    /// Wall time of the run, s (the one column that differs between two runs of the same sample).
    pub wall_time_s: f64,
}

impl Row {
    /// The row of a run that finished with `summary`.
    pub fn of(index: u64, seed: u64, values: BTreeMap<String, Value>, s: &Summary, wall_time_s: f64) -> Self {
        let phase = |name: &str| s.phases.iter().find(|p| p.name == name);
        let (exit, exit_reason, exit_time) = match &s.exit_status {
            Some(e) => (e.name().to_string(), e.detail(), e.t()),
            None => ("running".into(), String::new(), s.sim_time_s),
        };
        let count =
            |kind: &str| s.picks.iter().chain(&s.misses).filter(|e| Event::kind(e) == kind).count() as u64;
        Self {
            index,
            seed,
            values,
            controller: s.controller.to_string(),
            exit,
            exit_reason,
            exit_time,
            picks: count("pick"),
            misses: count("miss"),
            unpicked: s.unpicked.len() as u64,
            max_miss_distance: s.picks.iter().chain(&s.misses).fold(0.0, |m, e| match e {
                Event::Pick { miss_distance: d, .. } | Event::Miss { closest_distance: d, .. } => m.max(*d),
                _ => m,
            }),
            max_relative_speed: s.picks.iter().chain(&s.misses).fold(0.0, |m, e| match e {
                Event::Pick { relative_speed: v, .. } | Event::Miss { contact_speed: Some(v), .. } => {
                    m.max(*v)
                }
                _ => m,
            }),
            intercept_aborts: s.intercepts.iter().filter(|e| Event::kind(e) == "intercept_aborted").count()
                as u64,
            swoop_rms_x: phase("swoop").map_or(0.0, |p| p.rms.x),
            swoop_rms_z: phase("swoop").map_or(0.0, |p| p.rms.z),
            swoop_max_x: phase("swoop").map_or(0.0, |p| p.max.x),
            swoop_max_z: phase("swoop").map_or(0.0, |p| p.max.z),
            stabilise_rms_z: phase("stabilise").map_or(0.0, |p| p.rms.z),
            max_z_error_after_first_pick: s.max_z_error_after_first_pick,
            max_payload_swing: s.max_payload_swing.iter().copied().fold(0.0, f64::max),
            saturated_steps: s.saturated_steps.iter().sum(),
            singular_allocations: s.singular_allocations,
            steps: s.steps,
            wall_time_s,
        }
    }

    /// The row of a sample whose values did not make a valid scenario.
    pub fn invalid(
        index: u64,
        seed: u64,
        values: BTreeMap<String, Value>,
        controller: &str,
        rule: String,
    ) -> Self {
        Self {
            index,
            seed,
            values,
            controller: controller.to_string(),
            exit: "invalid".into(),
            exit_reason: rule,
            exit_time: 0.0,
            picks: 0,
            misses: 0,
            unpicked: 0,
            max_miss_distance: 0.0,
            max_relative_speed: 0.0,
            intercept_aborts: 0,
            swoop_rms_x: 0.0,
            swoop_rms_z: 0.0,
            swoop_max_x: 0.0,
            swoop_max_z: 0.0,
            stabilise_rms_z: 0.0,
            max_z_error_after_first_pick: 0.0,
            max_payload_swing: 0.0,
            saturated_steps: 0,
            singular_allocations: 0,
            steps: 0,
            wall_time_s: 0.0,
        }
    }

    /// Whether two rows record the same run (all but the wall time).
    pub fn same_run(&self, other: &Row) -> bool {
        Row { wall_time_s: 0.0, ..self.clone() } == Row { wall_time_s: 0.0, ..other.clone() }
    }
}

/// The rows recorded in `dir` (none if it has no record), by index; a line cut short by an
/// interrupted write is skipped.
pub fn read(dir: &Path) -> anyhow::Result<BTreeMap<u64, Row>> {
    let path = dir.join(ROWS);
    let mut rows = BTreeMap::new();
    let Ok(file) = File::open(&path) else { return Ok(rows) };
    for line in BufReader::new(file).lines() {
        let line = line?;
        if let Ok(row) = serde_json::from_str::<Row>(&line) {
            rows.insert(row.index, row);
        }
    }
    Ok(rows)
}

/// Appends rows to the record in `dir`, each line written whole and flushed.
pub struct Recorder(File);

impl Recorder {
    /// The record of `dir`, created if missing. A last line cut short (the process killed while it
    /// wrote it: a lost node, SIGKILL) is dropped, so the next row starts a line of its own rather
    /// than being glued to the fragment and lost with it; that run is done again.
    pub fn open(dir: &Path) -> anyhow::Result<Self> {
        let path = dir.join(ROWS);
        let mut file = std::fs::OpenOptions::new().create(true).read(true).append(true).open(&path)?;
        let mut text = Vec::new();
        std::io::Read::read_to_end(&mut file, &mut text)?;
        if text.last().is_some_and(|&b| b != b'\n') {
            let whole = text.iter().rposition(|&b| b == b'\n').map_or(0, |i| i + 1);
            file.set_len(whole as u64)?;
        }
        Ok(Self(file))
    }

    /// Appends `row`.
    pub fn append(&mut self, row: &Row) -> anyhow::Result<()> {
        let mut line = serde_json::to_string(row)?;
        line.push('\n');
        self.0.write_all(line.as_bytes())?;
        Ok(())
    }
}

/// A column: its name and how to read it from a row.
type Column<T> = (&'static str, fn(&Row) -> T);

/// The numeric columns, in order.
const NUMBERS: [Column<f64>; 13] = [
    ("exit_time", |r| r.exit_time),
    ("swoop_rms_x", |r| r.swoop_rms_x),
    ("swoop_rms_z", |r| r.swoop_rms_z),
    ("swoop_max_x", |r| r.swoop_max_x),
    ("swoop_max_z", |r| r.swoop_max_z),
    ("stabilise_rms_z", |r| r.stabilise_rms_z),
    ("max_z_error_after_first_pick", |r| r.max_z_error_after_first_pick),
    ("max_payload_swing", |r| r.max_payload_swing),
    ("wall_time_s", |r| r.wall_time_s),
    ("picks", |r| r.picks as f64),
    ("misses", |r| r.misses as f64),
    ("max_miss_distance", |r| r.max_miss_distance),
    ("max_relative_speed", |r| r.max_relative_speed),
];
/// The count columns, in order (the first two, index and seed, lead every row).
const COUNTS: [Column<u64>; 7] = [
    ("index", |r| r.index),
    ("seed", |r| r.seed),
    ("saturated_steps", |r| r.saturated_steps),
    ("singular_allocations", |r| r.singular_allocations),
    ("steps", |r| r.steps),
    ("unpicked", |r| r.unpicked),
    ("intercept_aborts", |r| r.intercept_aborts),
];

/// A varied parameter's value as text (a name as is, a number in shortest round-trip form).
fn text(v: &Value) -> String {
    match v {
        Value::String(s) => s.clone(),
        other => other.to_string(),
    }
}

/// The fixed columns of the results, after the varied parameters.
const FIXED: [&str; 3] = ["controller", "exit", "exit_reason"];

/// The column names of the varied parameters `paths`: each path as it stands, but one named like
/// a fixed column (`controller`, when the campaign varies the controller) is `param.` and its
/// name, so that every column name is unique (pyarrow and pandas select columns by name).
pub fn parameter_columns(paths: &[String]) -> Vec<String> {
    let fixed = |p: &str| {
        ["index", "seed"].contains(&p)
            || FIXED.contains(&p)
            || NUMBERS.iter().any(|(n, _)| *n == p)
            || COUNTS[2..].iter().any(|(n, _)| *n == p)
    };
    paths.iter().map(|p| if fixed(p) { format!("param.{p}") } else { p.clone() }).collect()
}

/// Writes `results.csv`: one row per run, the varied parameters by path after the index and seed.
pub fn write_csv(path: &Path, paths: &[String], rows: &[&Row]) -> anyhow::Result<()> {
    let mut w = std::io::BufWriter::new(File::create(path)?);
    let columns = parameter_columns(paths);
    let mut header: Vec<&str> = vec!["index", "seed"];
    header.extend(columns.iter().map(String::as_str));
    header.extend(FIXED);
    header.extend(NUMBERS.iter().map(|(n, _)| *n));
    header.extend(COUNTS[2..].iter().map(|(n, _)| *n));
    writeln!(w, "{}", header.join(","))?;
    for r in rows {
        let mut cells = vec![r.index.to_string(), r.seed.to_string()];
        cells.extend(paths.iter().map(|p| r.values.get(p).map(text).unwrap_or_default()));
        cells.extend([
            r.controller.clone(),
            r.exit.clone(),
            format!("\"{}\"", r.exit_reason.replace('"', "\"\"")),
        ]);
        cells.extend(NUMBERS.iter().map(|(_, f)| f(r).to_string()));
        cells.extend(COUNTS[2..].iter().map(|(_, f)| f(r).to_string()));
        writeln!(w, "{}", cells.join(","))?;
    }
    w.flush()?;
    Ok(())
}

/// Writes `results.parquet`: the same columns as the CSV; a varied parameter is a DOUBLE column
/// when every value is a number, else a UTF-8 one.
pub fn write_parquet(path: &Path, paths: &[String], rows: &[&Row]) -> anyhow::Result<()> {
    let numeric: Vec<bool> =
        paths.iter().map(|p| rows.iter().all(|r| r.values.get(p).is_some_and(Value::is_number))).collect();
    // Built, not parsed: a path such as `mission.object_masses[1]` is a column name as it stands.
    let field = |name: &str, ty: PhysicalType| -> anyhow::Result<TypePtr> {
        let mut b = Type::primitive_type_builder(name, ty).with_repetition(Repetition::REQUIRED);
        if ty == PhysicalType::BYTE_ARRAY {
            b = b.with_converted_type(ConvertedType::UTF8);
        }
        Ok(Arc::new(b.build()?))
    };
    let mut fields = vec![field("index", PhysicalType::INT64)?, field("seed", PhysicalType::INT64)?];
    for (p, &num) in parameter_columns(paths).iter().zip(&numeric) {
        fields.push(field(p, if num { PhysicalType::DOUBLE } else { PhysicalType::BYTE_ARRAY })?);
    }
    for n in FIXED {
        fields.push(field(n, PhysicalType::BYTE_ARRAY)?);
    }
    for (n, _) in &NUMBERS {
        fields.push(field(n, PhysicalType::DOUBLE)?);
    }
    for (n, _) in &COUNTS[2..] {
        fields.push(field(n, PhysicalType::INT64)?);
    }
    let schema = Arc::new(Type::group_type_builder("campaign").with_fields(fields).build()?);
    let props = Arc::new(WriterProperties::builder().set_created_by("mluas-server campaign".into()).build());
    let mut writer = SerializedFileWriter::new(File::create(path)?, schema, props)?;
    let mut group = writer.next_row_group()?;
    let ints = |f: fn(&Row) -> u64| rows.iter().map(|r| f(r) as i64).collect::<Vec<i64>>();
    let strings =
        |f: &dyn Fn(&Row) -> String| rows.iter().map(|r| ByteArray::from(f(r).as_str())).collect::<Vec<_>>();
    let mut columns: Vec<Values> = vec![Values::Int(ints(|r| r.index)), Values::Int(ints(|r| r.seed))];
    for (p, &num) in paths.iter().zip(&numeric) {
        columns.push(if num {
            Values::Double(rows.iter().map(|r| r.values[p].as_f64().unwrap_or(f64::NAN)).collect())
        } else {
            Values::Text(strings(&|r: &Row| r.values.get(p).map(text).unwrap_or_default()))
        });
    }
    columns.push(Values::Text(strings(&|r: &Row| r.controller.clone())));
    columns.push(Values::Text(strings(&|r: &Row| r.exit.clone())));
    columns.push(Values::Text(strings(&|r: &Row| r.exit_reason.clone())));
    columns.extend(NUMBERS.iter().map(|(_, f)| Values::Double(rows.iter().map(|r| f(r)).collect())));
    columns.extend(COUNTS[2..].iter().map(|(_, f)| Values::Int(ints(*f))));
    let mut columns = columns.into_iter();
    while let Some(mut col) = group.next_column()? {
        match columns.next() {
            Some(Values::Int(v)) => {
                col.typed::<Int64Type>().write_batch(&v, None, None)?;
            }
            Some(Values::Double(v)) => {
                col.typed::<DoubleType>().write_batch(&v, None, None)?;
            }
            Some(Values::Text(v)) => {
                col.typed::<ByteArrayType>().write_batch(&v, None, None)?;
            }
            None => anyhow::bail!("the parquet schema has more columns than the rows"),
        }
        col.close()?;
    }
    group.close()?;
    writer.close()?;
    Ok(())
}

/// One column's values, as Parquet takes them.
enum Values {
    Int(Vec<i64>),
    Double(Vec<f64>),
    Text(Vec<ByteArray>),
}
/// Whether a run succeeded: it completed and picked every object.
pub fn success(r: &Row) -> bool {
    r.exit == "completed" && r.misses == 0 && r.unpicked == 0
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(index: u64) -> Row {
        Row::invalid(index, index, BTreeMap::new(), "aismc", "a rule".into())
    }

    #[test]
    fn a_record_cut_mid_line_by_a_kill_keeps_its_whole_rows_and_the_next_one() {
        let dir = std::env::temp_dir().join(format!("mluas-rows-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let mut r = Recorder::open(&dir).unwrap();
        r.append(&row(0)).unwrap();
        r.append(&row(1)).unwrap();
        drop(r);
        // The kill: half of row 2's line on disk.
        let line = serde_json::to_string(&row(2)).unwrap();
        let mut f = std::fs::OpenOptions::new().append(true).open(dir.join(ROWS)).unwrap();
        f.write_all(&line.as_bytes()[..line.len() / 2]).unwrap();
        drop(f);
        assert_eq!(read(&dir).unwrap().len(), 2);
        // The resumed shard runs row 2 again and goes on.
        let mut r = Recorder::open(&dir).unwrap();
        r.append(&row(2)).unwrap();
        r.append(&row(3)).unwrap();
        drop(r);
        let rows = read(&dir).unwrap();
        let text = std::fs::read_to_string(dir.join(ROWS)).unwrap();
        std::fs::remove_dir_all(&dir).unwrap();
        assert_eq!(rows.keys().copied().collect::<Vec<_>>(), [0, 1, 2, 3]);
        assert_eq!(text.lines().count(), 4, "one line per row, the fragment gone: {text}");
    }
}
