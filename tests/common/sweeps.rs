//! What the sweep and target-mode tests share: their dataset, a sweep's
//! points, and the data's peak.

use std::path::Path;

use serde_json::Value;

use super::cli::{eval_json, ok, run, s, simulate};

/// A small noisy veined marble (the simulator's preset, reduced).
pub fn dataset(dir: &Path) -> String {
    let path = dir.join("vm.npy").display().to_string();
    simulate("veined-marble", &path, 20, 9);
    path
}

pub fn points(summary: &Value) -> Vec<Value> {
    summary["points"].as_array().unwrap().clone()
}

pub fn find(points: &[Value], t: u64, p: u64) -> Value {
    points
        .iter()
        .find(|x| x["T"] == t && x["P"] == p)
        .cloned()
        .unwrap_or_else(|| panic!("no point T={t} P={p}"))
}

/// The data's peak (the PSNR's), from `eval` of any file.
pub fn sweep_peak(data: &str) -> f64 {
    let dir = tempfile::tempdir().unwrap();
    let f = dir.path().join("p.sssf");
    ok(&run(&[
        "compress",
        data,
        "-o",
        &s(&f),
        "-T",
        "1",
        "-P",
        "0",
        "-q",
    ]));
    eval_json(&f, data)["data_max"].as_f64().unwrap()
}
