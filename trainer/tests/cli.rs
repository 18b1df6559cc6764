//! The `plume` command line, run as a user would.

use std::process::Command;

fn plume(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_plume"))
        .args(args)
        .output()
        .expect("plume runs")
}

#[test]
fn eval_json_has_exactly_the_documented_keys() {
    let out = plume(&[
        "eval",
        "--case",
        "isotropic-small",
        "--policy",
        "infotaxis",
        "--episodes",
        "64",
        "--json",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let stdout = String::from_utf8(out.stdout).unwrap();
    assert_eq!(
        stdout.lines().count(),
        1,
        "one JSON object on one line: {stdout}"
    );
    let v: serde_json::Value = serde_json::from_str(&stdout).unwrap();
    let keys: Vec<&str> = v.as_object().unwrap().keys().map(String::as_str).collect();
    assert_eq!(
        keys,
        [
            "case",
            "policy",
            "episodes",
            "seed",
            "mean_t",
            "mean_t_stderr",
            "p_fail",
            "p50_t",
            "p99_t",
            "mean_hits",
            "episodes_per_s",
            "wall_s"
        ]
    );
    assert_eq!(v["case"], "isotropic-small");
    assert_eq!(v["policy"], "infotaxis");
    assert_eq!(v["episodes"], 64);
    let mean_t = v["mean_t"].as_f64().unwrap();
    assert!((8.0..25.0).contains(&mean_t), "Mean T {mean_t}");
    assert!(v["p99_t"].as_f64().unwrap() > v["p50_t"].as_f64().unwrap());
}

#[test]
fn same_seed_same_numbers_whatever_the_threads() {
    let run = |threads: &str| {
        let out = plume(&[
            "eval",
            "--case",
            "windy-rare",
            "--policy",
            "greedy",
            "--episodes",
            "6",
            "--seed",
            "11",
            "--json",
            "--threads",
            threads,
            "--quiet",
        ]);
        assert!(out.status.success());
        let mut v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        let obj = v.as_object_mut().unwrap();
        obj.remove("episodes_per_s");
        obj.remove("wall_s");
        v
    };
    assert_eq!(run("1"), run("2"));
}

#[test]
fn bad_input_gives_a_clear_error() {
    let out = plume(&["eval", "--case", "isotropic-huge", "--policy", "infotaxis"]);
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("unknown case") && stderr.contains("isotropic-small"),
        "{stderr}"
    );
    let out = plume(&["eval", "--case", "isotropic-small", "--policy", "telepathy"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("unknown policy"));
    let out = plume(&[
        "eval",
        "--case",
        "isotropic-small",
        "--policy",
        "greedy",
        "--episodes",
        "0",
    ]);
    assert!(
        !out.status.success(),
        "zero episodes is an error, not one episode"
    );
}
