//! `mluas-server campaign` through its library entry points, on real files: a campaign's rows are a
//! function of the campaign alone (sharded and merged, resumed, or one sample alone, row for row
//! the same), its Parquet file reads back, and a bad campaign is refused before anything runs.

use std::path::{Path, PathBuf};

use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use mluas_batch::campaign::{self, Base, Options, Shard, rows};
use mluas_sim::scenario::ScenarioConfig;
use parquet::file::reader::{FileReader, SerializedFileReader};
use parquet::record::RowAccessor;

const CAMPAIGN: &str = r#"
samples = 4
seed = 11
duration = 60.0
sampling = "latin_hypercube"

[[parameters]]
path = "wind.mean_speed"
uniform = [0.0, 4.0]

[[parameters]]
path = "mission.object_masses[1]"
normal = { mean = 0.3, std = 0.1, min = 0.1, max = 0.6 }

[[parameters]]
path = "controller"
grid = ["aismc", "pd"]

[base]
[base.wind]
direction = 180.0
"#;

fn dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("mluas-campaign-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A base as a scenario alone (the command line reads it as a whole configuration file).
fn scenarios(base: Base<'_>) -> anyhow::Result<ScenarioConfig> {
    let text = match base {
        Base::File(f) => std::fs::read_to_string(f)?,
        Base::Table(t) => t.to_string(),
    };
    let s: ScenarioConfig = toml::from_str(&text)?;
    s.validate()?;
    Ok(s)
}

fn options(file: &Path, out: &Path) -> Options {
    let stop = Arc::new(AtomicBool::new(false));
    Options {
        config: file.to_path_buf(),
        out: out.to_path_buf(),
        jobs: 2,
        shard: None,
        only: None,
        scenarios,
        stop,
    }
}

fn same(a: &std::collections::BTreeMap<u64, rows::Row>, b: &std::collections::BTreeMap<u64, rows::Row>) {
    assert_eq!(a.keys().collect::<Vec<_>>(), b.keys().collect::<Vec<_>>());
    for (i, r) in a {
        assert!(r.same_run(&b[i]), "sample {i}: {r:?} vs {:?}", b[i]);
    }
}

#[test]
fn shards_merged_a_resumed_campaign_and_one_sample_alone_are_the_campaign_row_for_row() {
    let root = dir("rows");
    let file = root.join("campaign.toml");
    std::fs::write(&file, CAMPAIGN).unwrap();

    let whole = root.join("whole");
    let (n, interrupted) = campaign::execute(&options(&file, &whole)).unwrap();
    assert_eq!((n, interrupted), (8, false));
    let all = rows::read(&whole).unwrap();
    assert_eq!(all.len(), 8);
    assert_eq!(all.values().filter(|r| r.controller == "pd").count(), 4, "the grid's second cell");
    assert!(all.values().all(|r| r.exit != "invalid"), "{all:?}");
    assert!(all.values().filter(|r| r.controller == "aismc").all(|r| r.exit == "completed" && r.picks == 3));

    // Three shards, merged.
    let shards: Vec<PathBuf> = (1..=3)
        .map(|k| {
            let out = root.join(format!("shard{k}"));
            let o = Options { shard: Some(Shard { k, n: 3 }), ..options(&file, &out) };
            campaign::execute(&o).unwrap();
            out
        })
        .collect();
    assert_eq!(rows::read(&shards[0]).unwrap().keys().copied().collect::<Vec<_>>(), [0, 3, 6]);
    let merged = root.join("merged");
    assert_eq!(campaign::merge(&shards, &merged).unwrap(), 8);
    same(&all, &rows::read(&merged).unwrap());

    // Resumed: two rows lost from the record, the same command runs those two only.
    let record = whole.join(rows::ROWS);
    let text = std::fs::read_to_string(&record).unwrap();
    let kept: Vec<&str> = text.lines().take(6).collect();
    std::fs::write(&record, kept.join("\n") + "\n").unwrap();
    assert_eq!(campaign::execute(&options(&file, &whole)).unwrap().0, 2);
    same(&all, &rows::read(&whole).unwrap());

    // One sample alone.
    let alone = root.join("alone");
    campaign::execute(&Options { only: Some(5), ..options(&file, &alone) }).unwrap();
    let one = rows::read(&alone).unwrap();
    assert!(one[&5].same_run(&all[&5]));

    // The results: CSV with a column per varied parameter, Parquet with the same rows.
    let csv = std::fs::read_to_string(whole.join("results.csv")).unwrap();
    let header = csv.lines().next().unwrap();
    // The varied `controller` is named apart from the controller that flew: every name once.
    assert!(
        header.starts_with(
            "index,seed,wind.mean_speed,mission.object_masses[1],param.controller,controller,exit,"
        ),
        "{header}"
    );
    let names: std::collections::BTreeSet<&str> = header.split(',').collect();
    assert_eq!(names.len(), header.split(',').count(), "column names unique: {header}");
    let schema =
        SerializedFileReader::new(std::fs::File::open(whole.join("results.parquet")).unwrap()).unwrap();
    let fields = schema.metadata().file_metadata().schema().get_fields().iter().map(|f| f.name().to_string());
    assert_eq!(fields.collect::<Vec<_>>().join(","), header, "the Parquet columns are the CSV's");
    assert_eq!(csv.lines().count(), 9);
    let reader =
        SerializedFileReader::new(std::fs::File::open(whole.join("results.parquet")).unwrap()).unwrap();
    assert_eq!(reader.metadata().file_metadata().num_rows(), 8);
    let first = reader.get_row_iter(None).unwrap().next().unwrap().unwrap();
    assert_eq!(first.get_long(0).unwrap(), 0);
    assert_eq!(first.get_double(2).unwrap(), all[&0].values["wind.mean_speed"].as_f64().unwrap());
    let report = std::fs::read_to_string(whole.join("report.md")).unwrap();
    assert!(report.contains("| aismc | 4 | 100.0 % |"), "{report}");
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn a_bad_campaign_is_refused_with_the_field_named_before_anything_runs() {
    let root = dir("bad");
    let file = root.join("campaign.toml");
    for (text, field) in [
        ("samples = 3\n[[parameters]]\npath = \"plant.mass\"\nuniform = [0, 1]\n", "parameters[0].path"),
        ("samples = 3\n[[parameters]]\npath = \"plant.m_r\"\nuniform = [1, 0]\n", "parameters[0].uniform"),
        ("samples = 3\nsamles = 4\n", "samles"),
        ("samples = 3\nbase = \"missing.toml\"\n", "missing.toml"),
    ] {
        std::fs::write(&file, text).unwrap();
        let out = root.join("out");
        let e = format!("{:#}", campaign::execute(&options(&file, &out)).unwrap_err());
        assert!(e.contains(field), "{text}: {e}");
        assert!(!out.join(rows::ROWS).exists(), "nothing ran");
    }
    let _ = std::fs::remove_dir_all(&root);
}
