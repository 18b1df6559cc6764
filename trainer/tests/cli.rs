//! The `plume` command line, run as a user would.

use std::process::Command;

fn plume(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_plume"))
        .args(args)
        .output()
        .expect("plume runs")
}

/// `plume args`, which must succeed (its stderr is shown if it does not).
fn plume_ok(args: &[&str]) -> std::process::Output {
    let out = plume(args);
    assert!(
        out.status.success(),
        "plume {}: {}",
        args.join(" "),
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

#[test]
fn eval_json_has_exactly_the_documented_keys() {
    let out = plume_ok(&[
        "eval",
        "--case",
        "isotropic-small",
        "--policy",
        "infotaxis",
        "--episodes",
        "64",
        "--json",
    ]);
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

/// `--no-averaging` runs a value network once per successor instead of once per symmetric
/// copy: other decisions, so other figures on the same searches; any other policy is refused.
#[test]
fn no_averaging_changes_a_value_networks_decisions_and_refuses_other_policies() {
    let file = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../fixtures/policies/dqn-isotropic-small-32x2-i8.plume"
    );
    let eval = |extra: &[&str]| {
        let mut args = vec![
            "eval",
            "--case",
            "isotropic-small",
            "--policy-file",
            file,
            "--episodes",
            "60",
            "--json",
            "--quiet",
        ];
        args.extend_from_slice(extra);
        let out = plume_ok(&args);
        serde_json::from_slice::<serde_json::Value>(&out.stdout).unwrap()
    };
    let (averaged, single) = (eval(&[]), eval(&["--no-averaging"]));
    assert_eq!(
        single["policy"],
        "dqn-isotropic-small-32x2-i8.plume (no averaging)"
    );
    assert_ne!(averaged["mean_t"], single["mean_t"]);
    let out = plume(&[
        "eval",
        "--case",
        "isotropic-small",
        "--policy",
        "infotaxis",
        "--no-averaging",
    ]);
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(stderr.lines().count(), 1, "{stderr}");
    assert!(stderr.contains("not a value network"), "{stderr}");
}

/// `--two-step` decides by a two-step lookahead over a heuristic's or a feature network's own
/// scores (other decisions on the same searches, a name that says so), and refuses a policy
/// that has no such scores with one line.
#[test]
fn two_step_extends_one_step_policies_and_refuses_the_others() {
    let feature_file = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../fixtures/policies/search-windy-detections.plume"
    );
    let eval = |case: &str, policy: [&str; 2], extra: &[&str]| {
        let mut args = vec!["eval", "--case", case, policy[0], policy[1]];
        args.extend_from_slice(&["--episodes", "40", "--json", "--quiet"]);
        args.extend_from_slice(extra);
        serde_json::from_slice::<serde_json::Value>(&plume_ok(&args).stdout).unwrap()
    };
    for (case, policy, name) in [
        (
            "isotropic-7x7",
            ["--policy", "infotaxis"],
            "infotaxis (two-step)",
        ),
        (
            "windy-21x11",
            ["--policy", "space-aware-infotaxis"],
            "space-aware-infotaxis (two-step)",
        ),
        (
            "windy-detections",
            ["--policy-file", feature_file],
            "search-windy-detections.plume (two-step)",
        ),
    ] {
        let (one, two) = (eval(case, policy, &[]), eval(case, policy, &["--two-step"]));
        assert_eq!(two["policy"], name);
        assert_ne!(one["mean_t"], two["mean_t"], "{name}");
        assert!(two["mean_t"].as_f64().is_some_and(f64::is_finite), "{name}");
    }
    for policy in [
        ["--policy", "greedy"],
        [
            "--policy-file",
            concat!(
                env!("CARGO_MANIFEST_DIR"),
                "/../fixtures/policies/dqn-isotropic-small-32x2-i8.plume"
            ),
        ],
    ] {
        let out = plume(&[
            "eval",
            "--case",
            "isotropic-small",
            policy[0],
            policy[1],
            "--two-step",
        ]);
        assert!(!out.status.success());
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(stderr.lines().count(), 1, "{stderr}");
        assert!(stderr.contains("no two-step lookahead"), "{stderr}");
    }
}

/// `--baseline` runs a second policy on the same searches: each run's figures are those of
/// its own `plume eval`, and the difference's paired standard error is 0 against itself and
/// below the unpaired one against another policy that shares the searches' start.
#[test]
fn a_baseline_runs_on_the_same_searches_and_the_difference_is_paired() {
    let eval = |extra: &[&str]| {
        let mut args = vec!["eval", "--case", "windy-21x11", "--episodes", "300"];
        args.extend_from_slice(&["--json", "--quiet"]);
        args.extend_from_slice(extra);
        serde_json::from_slice::<serde_json::Value>(&plume_ok(&args).stdout).unwrap()
    };
    let f = |v: &serde_json::Value| v.as_f64().unwrap();
    let itself = eval(&["--policy", "infotaxis", "--baseline", "infotaxis"]);
    assert_eq!(f(&itself["baseline"]["difference"]), 0.0);
    assert_eq!(f(&itself["baseline"]["difference_stderr"]), 0.0);

    let paired = eval(&[
        "--policy",
        "space-aware-infotaxis",
        "--baseline",
        "infotaxis",
    ]);
    let (policy, baseline) = (
        eval(&["--policy", "space-aware-infotaxis"]),
        eval(&["--policy", "infotaxis"]),
    );
    assert_eq!(paired["mean_t"], policy["mean_t"]);
    assert_eq!(paired["baseline"]["mean_t"], baseline["mean_t"]);
    assert_eq!(paired["baseline"]["policy"], "infotaxis");
    let difference = f(&paired["baseline"]["difference"]);
    assert_eq!(difference, f(&policy["mean_t"]) - f(&baseline["mean_t"]));
    let unpaired = f(&policy["mean_t_stderr"]).hypot(f(&baseline["mean_t_stderr"]));
    let stderr = f(&paired["baseline"]["difference_stderr"]);
    assert!(
        stderr > 0.0 && stderr < unpaired,
        "{stderr} against {unpaired}"
    );

    let out = plume(&[
        "eval",
        "--case",
        "windy-21x11",
        "--policy",
        "infotaxis",
        "--baseline",
        "greedy",
        "--shard",
        "0/2",
        "--out",
        "part.json",
    ]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("--baseline"));
}

/// The QMDP vectors of `isotropic-small` in the solver ordering of `plume export pomdp`, as
/// APPL writes a `.policy` (6 significant digits): one vector per action, valued
/// `-(1 + |d'|_1)`, `d'` the offset after the move.
fn qmdp_policy_for_isotropic_small() -> String {
    use plume_runtime::case::Preset;
    use plume_runtime::grid::Action;
    use plume_trainer::io::pomdp_export::{solver_state_offset, solver_successor};
    let grid = Preset::IsotropicSmall.case().grid();
    let mut xml = format!(
        "<?xml version='1.0' encoding='ISO-8859-1'?>\n<Policy version=\"0.1\" type=\"value\" \
         model=\"isotropic-small.pomdp\">\n<AlphaVector vectorLength=\"{}\" numObsValue=\"1\" \
         numVectors=\"4\">\n",
        grid.offsets()
    );
    for action in Action::ALL {
        let values: Vec<String> = (0..grid.offsets())
            .map(|k| {
                if k == 0 {
                    return "0".to_string();
                }
                let (dx, dy) = solver_state_offset(grid, solver_successor(grid, k, action));
                format!("{:.5e}", -(1.0 + (dx.abs() + dy.abs()) as f64))
            })
            .collect();
        xml += &format!(
            "<Vector action=\"{}\" obsValue=\"0\">{} </Vector>\n",
            action.index(),
            values.join(" ")
        );
    }
    xml + "</AlphaVector>\n</Policy>\n"
}

/// export pomdp -> (a solver's .policy) -> import sarsop -> inspect -> eval, as a user runs it.
#[test]
fn sarsop_policy_round_trip_through_the_command_line() {
    let dir = tempfile::tempdir().unwrap();
    let path = |name: &str| dir.path().join(name).to_str().unwrap().to_string();
    plume_ok(&[
        "export",
        "pomdp",
        "--case",
        "isotropic-small",
        "--discount",
        "0.98",
        "--out",
        &path("small.pomdp"),
    ]);
    let pomdp = std::fs::read_to_string(path("small.pomdp")).unwrap();
    assert!(pomdp.contains("discount: 0.98") && pomdp.contains("states: 1369"));

    std::fs::write(path("small.policy"), qmdp_policy_for_isotropic_small()).unwrap();
    plume_ok(&[
        "import",
        "sarsop",
        &path("small.policy"),
        "--case",
        "isotropic-small",
        "--out",
        &path("qmdp.plume"),
    ]);

    let out = plume_ok(&["inspect", &path("qmdp.plume")]);
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(text.contains("alpha-vectors"), "{text}");
    assert!(text.contains("4 of 1369 entries"), "{text}");

    let out = plume_ok(&[
        "eval",
        "--case",
        "isotropic-small",
        "--policy-file",
        &path("qmdp.plume"),
        "--episodes",
        "200",
        "--json",
        "--quiet",
    ]);
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["policy"], "qmdp.plume");
    let mean_t = v["mean_t"].as_f64().unwrap();
    // QMDP heads for the most likely source: it finds it, more slowly than infotaxis.
    assert!((10.0..200.0).contains(&mean_t), "{v}");

    plume_ok(&[
        "plot",
        "trajectory",
        "--case",
        "isotropic-small",
        "--policy-file",
        &path("qmdp.plume"),
        "--seed",
        "1",
        "--out",
        &path("qmdp.png"),
    ]);
    assert!(std::fs::metadata(path("qmdp.png")).unwrap().len() > 1000);

    // A policy file made for another case is refused before any episode runs.
    let out = plume(&[
        "eval",
        "--case",
        "isotropic-large",
        "--policy-file",
        &path("qmdp.plume"),
        "--episodes",
        "10",
    ]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("another case"), "{err}");
}

#[test]
fn corrupt_policy_file_is_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("junk.plume");
    std::fs::write(&file, b"PLUMEPOL\x01\x00\x00\x00garbage").unwrap();
    let out = plume(&["inspect", file.to_str().unwrap()]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("truncated") || err.contains("inconsistent"),
        "{err}"
    );
}

#[test]
fn unbounded_inputs_are_refused_with_a_clear_error() {
    // A device that never ends is read up to the limit and refused, not until memory runs out.
    let out = plume(&["inspect", "/dev/zero"]);
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("/dev/zero is larger than"), "{err}");
    // Thread counts far past the machine's cores.
    let out = plume(&[
        "eval",
        "--case",
        "isotropic-7x7",
        "--policy",
        "greedy",
        "--episodes",
        "5",
        "--threads",
        "100000",
    ]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("100000 threads: give 1 to"), "{err}");
    // A plot that cannot be written is refused before the episodes run.
    let dir = tempfile::tempdir().unwrap();
    let plot = dir.path().join("missing").join("t.png");
    let out = plume(&[
        "eval",
        "--case",
        "isotropic-small",
        "--policy",
        "infotaxis",
        "--episodes",
        "100000",
        "--plot",
        plot.to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("t.png") && !err.contains("Mean T"), "{err}");
    assert!(String::from_utf8_lossy(&out.stdout).is_empty());
}

#[test]
fn an_error_is_one_line_even_with_backtraces_asked_for() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("junk.plume");
    std::fs::write(&file, b"PLUMEPOL\x01\x00\x00\x00garbage").unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_plume"))
        .args(["inspect", file.to_str().unwrap()])
        .env("RUST_BACKTRACE", "1")
        .output()
        .expect("plume runs");
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(err.lines().count(), 1, "{err}");
    // The chain, outermost first: which file, then what is wrong with it.
    assert!(err.starts_with("plume: error: loading "), "{err}");
    assert!(err.contains("junk.plume: "), "{err}");
}

/// OTTO's Keras file -> plume policy file -> inspect -> eval, as the README shows it.
#[test]
fn otto_keras_import_inspect_and_eval() {
    let dir = tempfile::tempdir().unwrap();
    let out_file = dir.path().join("zoo.plume");
    let h5 = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../fixtures/reference/otto-zoo/zoo_model_2_1_4.h5"
    );
    plume_ok(&[
        "import",
        "otto-keras",
        h5,
        "--case",
        "isotropic-zoo-r4",
        "--out",
        out_file.to_str().unwrap(),
    ]);
    let out = plume(&["inspect", out_file.to_str().unwrap()]);
    let text = String::from_utf8(out.stdout).unwrap();
    for expected in [
        "value-network",
        "1369-128-128-128-1 (f32 weights)",
        "parameters   208513",
        "834120 bytes",
        "D4",
    ] {
        assert!(text.contains(expected), "{expected:?} not in\n{text}");
    }
    let out = plume_ok(&[
        "eval",
        "--case",
        "isotropic-zoo-r4",
        "--policy-file",
        out_file.to_str().unwrap(),
        "--episodes",
        "16",
        "--json",
        "--quiet",
    ]);
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let mean_t = v["mean_t"].as_f64().unwrap();
    // 20,000 episodes give 10.09; 16 are noisy but nowhere near a broken policy.
    assert!((5.0..20.0).contains(&mean_t), "{v}");
    // The zoo network is for its own case only.
    let out = plume(&[
        "import",
        "otto-keras",
        h5,
        "--case",
        "isotropic-large",
        "--out",
        dir.path().join("x.plume").to_str().unwrap(),
    ]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("1369 inputs"));
}

#[test]
fn perseus_prune_inspect_and_eval_through_the_command_line() {
    let dir = tempfile::tempdir().unwrap();
    // A 12-stage solve of the 7x7 case into `out`, evaluated every `eval_every` stages, with
    // `extra` options.
    let solve_7x7 = |out: &std::path::Path, eval_every: &str, extra: &[&str]| {
        let mut args = vec![
            "train",
            "perseus",
            "--case",
            "isotropic-7x7",
            "--beliefs",
            "300",
            "--stages",
            "12",
            "--eval-every",
            eval_every,
            "--eval-episodes",
            "200",
            "--quiet",
            "--out",
            out.to_str().unwrap(),
        ];
        args.extend_from_slice(extra);
        plume_ok(&args)
    };
    let full = dir.path().join("perseus.plume");
    let stages = dir.path().join("stages");
    let out = solve_7x7(&full, "4", &["--save-stages", stages.to_str().unwrap()]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("best: stage"), "{stderr}");
    // Every evaluated stage's file, and only those; the one kept is the best stage's.
    let mut saved: Vec<String> = std::fs::read_dir(&stages)
        .unwrap()
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .collect();
    saved.sort();
    assert_eq!(
        saved,
        ["stage-004.plume", "stage-008.plume", "stage-012.plume"]
    );
    let best: usize = stderr
        .split("best: stage ")
        .nth(1)
        .and_then(|rest| rest.split(',').next())
        .unwrap()
        .parse()
        .unwrap();
    assert_eq!(
        std::fs::read(stages.join(format!("stage-{best:03}.plume"))).unwrap(),
        std::fs::read(&full).unwrap()
    );
    // The log has a header and one line per stage; the curve is a PNG.
    let log = std::fs::read_to_string(full.with_extension("csv")).unwrap();
    assert_eq!(log.lines().count(), 13, "{log}");
    assert!(log.starts_with("stage,vectors,"));
    let png = std::fs::read(full.with_extension("png")).unwrap();
    assert_eq!(&png[..4], b"\x89PNG");

    // The original Perseus's random order: the same stages, another set.
    let random = dir.path().join("random.plume");
    let out = solve_7x7(
        &random,
        "12",
        &[
            "--backup-order",
            "random",
            "--resample-every",
            "6",
            "--resample-beliefs",
            "50",
        ],
    );
    assert!(String::from_utf8_lossy(&out.stderr).contains("best: stage 12"));
    let random_log = std::fs::read_to_string(random.with_extension("csv")).unwrap();
    assert_eq!(random_log.lines().count(), 13, "{random_log}");
    assert_ne!(random_log, log);
    // Resampling nothing is refused before anything is collected, in one line.
    let refused = plume(&[
        "train",
        "perseus",
        "--case",
        "isotropic-7x7",
        "--resample-every",
        "2",
        "--resample-beliefs",
        "0",
        "--out",
        dir.path().join("refused.plume").to_str().unwrap(),
    ]);
    let stderr = String::from_utf8_lossy(&refused.stderr);
    assert!(!refused.status.success());
    assert!(
        stderr.contains("resampling needs") && stderr.trim().lines().count() == 1,
        "{stderr}"
    );
    assert!(!dir.path().join("refused.plume").exists());
    // The last column counts the beliefs: 300, then 350 from stage 6 on.
    let beliefs: Vec<&str> = random_log
        .lines()
        .skip(1)
        .map(|l| l.rsplit(',').next().unwrap())
        .collect();
    assert_eq!(beliefs[..5], ["300"; 5], "{random_log}");
    assert_eq!(beliefs[5..], ["350"; 7], "{random_log}");

    // Beliefs collected along another policy: the first solve's own searches, or two-step
    // infotaxis'; each gives other stages than infotaxis' beliefs.
    let collected_along = |extra: &[&str], name: &str| {
        let out_path = dir.path().join(name);
        solve_7x7(&out_path, "4", extra);
        std::fs::read_to_string(out_path.with_extension("csv")).unwrap()
    };
    let along_file = collected_along(
        &["--collect-policy-file", full.to_str().unwrap()],
        "along-file.plume",
    );
    let along_two_step = collected_along(&["--collect-two-step"], "along-two-step.plume");
    for other in [&along_file, &along_two_step] {
        assert_eq!(other.lines().count(), 13, "{other}");
        assert_ne!(other.lines().nth(1), log.lines().nth(1), "{other}");
    }
    assert_ne!(along_file, along_two_step);
    // Refused in one line before anything is collected: a heuristic without one-step
    // scores to look two steps ahead with, a policy file of another case.
    let isotropic_small = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../fixtures/policies/perseus-isotropic-small-90.plume"
    );
    let refused_path = dir.path().join("refused.plume");
    for (extra, says) in [
        (
            vec!["--collect-two-step", "--collect-policy", "greedy"],
            "two-step",
        ),
        (
            vec!["--collect-policy-file", isotropic_small],
            "isotropic-small",
        ),
    ] {
        let mut args = vec![
            "train",
            "perseus",
            "--case",
            "isotropic-7x7",
            "--quiet",
            "--out",
            refused_path.to_str().unwrap(),
        ];
        args.extend_from_slice(&extra);
        let out = plume(&args);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(
            !out.status.success() && stderr.contains(says) && stderr.trim().lines().count() == 1,
            "{extra:?}: {stderr}"
        );
        assert!(!refused_path.exists());
    }

    let small = dir.path().join("pruned.plume");
    let out = plume_ok(&[
        "prune",
        full.to_str().unwrap(),
        "--budget",
        "5",
        "--beliefs",
        "300",
        "--resample-rounds",
        "1",
        "--refine-stages",
        "1",
        "--eval-episodes",
        "100",
        "--eval-mode",
        "physical",
        "--eval-t-max",
        "60",
        "--out",
        small.to_str().unwrap(),
    ]);
    // Both rounds and the refinement are evaluated, and the best is kept.
    let stderr = String::from_utf8_lossy(&out.stderr);
    for line in ["round 0: 5 vectors", "round 1: 5 vectors", "refinement 1: "] {
        assert!(stderr.contains(line), "{stderr}");
    }
    assert!(
        stderr.contains("\nkept round ") || stderr.contains("\nkept refinement "),
        "{stderr}"
    );
    let inspect = plume_ok(&["inspect", small.to_str().unwrap()]);
    let text = String::from_utf8_lossy(&inspect.stdout);
    assert!(
        text.contains("alpha-vectors") && text.contains("vectors      5 of 169"),
        "{text}"
    );
    let eval = plume_ok(&[
        "eval",
        "--case",
        "isotropic-7x7",
        "--policy-file",
        small.to_str().unwrap(),
        "--episodes",
        "50",
        "--json",
        "--quiet",
    ]);
    let report: serde_json::Value = serde_json::from_slice(&eval.stdout).unwrap();
    assert!(report["mean_t"].as_f64().unwrap() > 0.0);

    // Refusals: a network is not prunable, a discount of 1 is not solvable.
    let bad = plume(&[
        "train",
        "perseus",
        "--case",
        "isotropic-7x7",
        "--gamma",
        "1",
        "--out",
        dir.path().join("x.plume").to_str().unwrap(),
    ]);
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("gamma < 1"));
    assert!(
        !dir.path().join("x.csv").exists(),
        "a refused solve writes nothing"
    );
    let network = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../fixtures/policies/zoo_model_2_1_4-i8.plume"
    );
    let bad = plume(&[
        "prune",
        network,
        "--budget",
        "5",
        "--out",
        dir.path().join("y.plume").to_str().unwrap(),
    ]);
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("is not an alpha-vector policy"));
}

#[test]
fn compress_stores_a_solved_set_in_low_rank_that_inspects_and_evaluates() {
    let dir = tempfile::tempdir().unwrap();
    let path = |name: &str| dir.path().join(name).to_str().unwrap().to_string();
    let full = path("perseus.plume");
    plume_ok(&[
        "train",
        "perseus",
        "--case",
        "isotropic-7x7",
        "--beliefs",
        "300",
        "--stages",
        "8",
        "--eval-every",
        "8",
        "--eval-episodes",
        "100",
        "--quiet",
        "--out",
        &full,
    ]);
    let text = String::from_utf8_lossy(&plume_ok(&["inspect", &full]).stdout).to_string();
    let count: usize = text
        .split("vectors      ")
        .nth(1)
        .and_then(|rest| rest.split(' ').next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("{text}"));
    assert!(count > 8, "{text}");

    // At full rank the stored set decides as the dense one (up to f32 rounding on ties).
    let whole = path("whole.plume");
    let rank = count.min(169).to_string();
    plume_ok(&["compress", &full, "--rank", &rank, "--out", &whole]);
    let eval = |file: &str, extra: &[&str]| -> serde_json::Value {
        let mut args = vec![
            "eval",
            "--case",
            "isotropic-7x7",
            "--policy-file",
            file,
            "--episodes",
            "300",
            "--json",
            "--quiet",
        ];
        args.extend_from_slice(extra);
        serde_json::from_slice(&plume_ok(&args).stdout).unwrap()
    };
    let report = eval(&whole, &["--compare-file", &full]);
    let agreement = report["agreement"]["fraction"].as_f64().unwrap();
    assert!(agreement > 0.99, "{report}");

    // Rank 3, fitted on beliefs of the set's own searches: the file says so and searches.
    let low = path("low.plume");
    let out = plume_ok(&[
        "compress",
        &full,
        "--rank",
        "3",
        "--beliefs",
        "200",
        "--out",
        &low,
    ]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains(&format!("{count} vectors of 169 entries"))
            && stderr.contains("in rank 3: ")
            && stderr.contains("values on the 200 sampled beliefs"),
        "{stderr}"
    );
    let text = String::from_utf8_lossy(&plume_ok(&["inspect", &low]).stdout).to_string();
    assert!(
        text.contains("low-rank-alpha-vectors")
            && text.contains(&format!("vectors      {count} of 169 entries, in rank 3"))
            && text.contains(&format!("parameters   {}", 3 * (169 + count))),
        "{text}"
    );
    assert!(eval(&low, &[])["mean_t"].as_f64().unwrap() > 0.0);
    // Rounds resampled along the low-rank policy's own searches: each is evaluated, the best
    // kept.
    let rounds = path("rounds.plume");
    let out = plume_ok(&[
        "compress",
        &full,
        "--rank",
        "3",
        "--beliefs",
        "100",
        "--resample-rounds",
        "2",
        "--eval-episodes",
        "100",
        "--out",
        &rounds,
    ]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    for line in [
        "round 0: fitted on 100 beliefs",
        "round 1: fitted on 200 beliefs",
        "round 2: fitted on 300 beliefs",
        "\nkept round ",
    ] {
        assert!(stderr.contains(line), "{line}: {stderr}");
    }
    // A low-rank file compresses further, within a number budget.
    let lower = path("lower.plume");
    let budget = (2 * (169 + count) + 1).to_string();
    let out = plume_ok(&["compress", &low, "--max-numbers", &budget, "--out", &lower]);
    assert!(String::from_utf8_lossy(&out.stderr).contains("in rank 2: "));

    // Refusals, in one line, writing nothing: a rank above the count, a budget below rank 1,
    // a network, and neither size given.
    let refused = path("refused.plume");
    let too_high = (count + 1).to_string();
    for (args, says) in [
        (
            vec!["compress", &full, "--rank", &too_high],
            "is above the set's",
        ),
        (
            vec!["compress", &full, "--max-numbers", "100"],
            "do not hold even rank 1",
        ),
        (vec!["compress", &full], "--rank"),
        (
            vec!["compress", &full, "--rank", "2", "--resample-rounds", "1"],
            "give --beliefs too",
        ),
    ] {
        let mut args = args;
        args.extend(["--out", &refused]);
        let out = plume(&args);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success() && stderr.contains(says), "{stderr}");
        assert!(!std::path::Path::new(&refused).exists());
    }
    let network = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../fixtures/policies/zoo_model_2_1_4-i8.plume"
    );
    let out = plume(&["compress", network, "--rank", "2", "--out", &refused]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success()
            && stderr.contains("is not an alpha-vector policy")
            && stderr.trim().lines().count() == 1,
        "{stderr}"
    );

    // A solve kept in a subspace of rank 8 around the set: written in that rank, at the
    // count of its own vectors.
    let solved = path("subspace.plume");
    let out = plume_ok(&[
        "train",
        "perseus",
        "--case",
        "isotropic-7x7",
        "--beliefs",
        "300",
        "--stages",
        "8",
        "--eval-every",
        "8",
        "--eval-episodes",
        "100",
        "--start",
        "blind",
        "--subspace-of",
        &full,
        "--rank",
        "8",
        "--quiet",
        "--out",
        &solved,
    ]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains(" vectors in rank 8, Mean T"), "{stderr}");
    let text = String::from_utf8_lossy(&plume_ok(&["inspect", &solved]).stdout).to_string();
    assert!(
        text.contains("low-rank-alpha-vectors") && text.contains("of 169 entries, in rank 8"),
        "{text}"
    );
    assert!(eval(&solved, &[])["mean_t"].as_f64().unwrap() > 0.0);
    // A budget in numbers, `rank × (entries + vectors)`: rank 8 × (169 + 70) holds 70
    // vectors, and this solve's first stage makes 7, so it runs; 8 × (169 + 5) holds 5,
    // and the solve stops before its first stage, with nothing to write.
    let budgeted = path("budgeted.plume");
    let solve_within = |numbers: &str, extra: &[&str]| {
        let mut args = vec![
            "train",
            "perseus",
            "--case",
            "isotropic-7x7",
            "--beliefs",
            "300",
            "--stages",
            "8",
            "--eval-every",
            "1",
            "--eval-episodes",
            "50",
            "--start",
            "blind",
            "--subspace-of",
            &full,
            "--rank",
            "8",
            "--max-numbers",
            numbers,
            "--quiet",
            "--out",
            &budgeted,
        ];
        args.extend_from_slice(extra);
        plume(&args)
    };
    let out = solve_within("1912", &[]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let kept = || {
        let text = String::from_utf8_lossy(&plume_ok(&["inspect", &budgeted]).stdout).to_string();
        text.split("vectors      ")
            .nth(1)
            .and_then(|rest| rest.split(' ').next())
            .and_then(|n| n.parse::<usize>().ok())
            .unwrap_or_else(|| panic!("{text}"))
    };
    assert!(kept() <= 70);
    std::fs::remove_file(&budgeted).unwrap();
    let out = solve_within("1392", &[]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && stderr.contains("(Budget)"),
        "{stderr}"
    );
    assert!(!std::path::Path::new(&budgeted).exists());
    // Cut to that budget instead, the same solve runs its 8 stages at 5 vectors or fewer.
    let out = solve_within("1392", &["--cut-to-budget"]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        out.status.success() && stderr.contains("(stopped: Stages)"),
        "{stderr}"
    );
    assert!(kept() <= 5);
    std::fs::remove_file(&budgeted).unwrap();
    // Refused in one line before anything is solved: a rank without its reference, a
    // reference that is a network or of another case.
    let small_solve = |extra: &[&str]| {
        let mut args = vec![
            "train",
            "perseus",
            "--case",
            "isotropic-7x7",
            "--beliefs",
            "50",
            "--stages",
            "1",
            "--quiet",
            "--out",
            &refused,
        ];
        args.extend_from_slice(extra);
        plume(&args)
    };
    let bundled = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../fixtures/policies/perseus-isotropic-small-90.plume"
    );
    // (clap's own usage message for the first.)
    for (extra, says, lines) in [
        (vec!["--rank", "4"], "--subspace-of", None),
        (
            vec!["--subspace-of", network, "--rank", "4"],
            "is not an alpha-vector policy",
            Some(1),
        ),
        (
            vec!["--subspace-of", bundled, "--rank", "4"],
            "another case",
            Some(1),
        ),
        (
            vec![
                "--subspace-of",
                &full,
                "--rank",
                "4",
                "--max-numbers",
                "600",
            ],
            "do not hold rank 4",
            Some(1),
        ),
        (
            vec!["--cut-to-budget"],
            "cutting to the budget needs a budget",
            Some(1),
        ),
        (
            vec!["--max-vectors", "0", "--cut-to-budget"],
            "a budget of at least one vector",
            Some(1),
        ),
    ] {
        let out = small_solve(&extra);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(
            !out.status.success()
                && stderr.contains(says)
                && lines.is_none_or(|n| stderr.trim().lines().count() == n),
            "{stderr}"
        );
        assert!(!std::path::Path::new(&refused).exists());
    }
}

/// A short `train dqn` on the tiny case, evaluated every 10 iterations on 100 searches, writing
/// `out` (`--eval-episodes`' value is at index 7).
fn dqn_on_7x7(out: &str) -> [&str; 11] {
    [
        "train",
        "dqn",
        "--case",
        "isotropic-7x7",
        "--eval-every",
        "10",
        "--eval-episodes",
        "100",
        "--quiet",
        "--out",
        out,
    ]
}

#[test]
fn dqn_train_resume_and_export_through_the_command_line() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("net.plume");
    let ck = dir.path().join("ck");
    let common = dqn_on_7x7(out.to_str().unwrap());
    let first: Vec<&str> = common
        .iter()
        .copied()
        .chain([
            "--hidden",
            "16,16",
            "--iterations",
            "10",
            "--checkpoint-dir",
            ck.to_str().unwrap(),
        ])
        .collect();
    let run = plume_ok(&first);
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(stderr.contains("f32: 3009 parameters"), "{stderr}");
    assert!(ck.join("checkpoint.bin").exists());

    // Resuming continues the same run to 20 iterations; hyperparameter flags are refused.
    let refused = plume(
        &common
            .iter()
            .copied()
            .chain(["--resume", ck.to_str().unwrap(), "--seed", "4"])
            .collect::<Vec<_>>(),
    );
    assert!(!refused.status.success());
    assert!(String::from_utf8_lossy(&refused.stderr).contains("checkpoint's hyperparameters"));
    // ... and so is evaluating the resumed run on other searches than its best so far.
    let mut other_evaluator: Vec<&str> = common
        .iter()
        .copied()
        .chain(["--resume", ck.to_str().unwrap(), "--iterations", "20"])
        .collect();
    other_evaluator[7] = "50";
    let refused = plume(&other_evaluator);
    assert!(!refused.status.success());
    assert!(
        String::from_utf8_lossy(&refused.stderr).contains("--eval-episodes 100"),
        "{}",
        String::from_utf8_lossy(&refused.stderr)
    );
    let resumed: Vec<&str> = common
        .iter()
        .copied()
        .chain(["--resume", ck.to_str().unwrap(), "--iterations", "20"])
        .collect();
    plume_ok(&resumed);
    let log = std::fs::read_to_string(out.with_extension("csv")).unwrap();
    assert_eq!(log.lines().count(), 21, "{log}");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.with_extension("json")).unwrap())
            .unwrap();
    assert_eq!(summary["iterations"], 20);
    assert!(summary["i8"]["bytes"].as_u64().unwrap() < summary["f32"]["bytes"].as_u64().unwrap());

    // Both files load and evaluate; inspect reports the network.
    let i8_file = dir.path().join("net-i8.plume");
    for file in [&out, &i8_file] {
        let eval = plume_ok(&[
            "eval",
            "--case",
            "isotropic-7x7",
            "--policy-file",
            file.to_str().unwrap(),
            "--episodes",
            "50",
            "--json",
        ]);
        let report: serde_json::Value = serde_json::from_slice(&eval.stdout).unwrap();
        assert!(report["mean_t"].as_f64().unwrap() > 0.0);
    }
    let inspect = plume_ok(&["inspect", i8_file.to_str().unwrap()]);
    assert!(String::from_utf8_lossy(&inspect.stdout).contains("i8"));

    // A damaged checkpoint is a clear error.
    let bytes = std::fs::read(ck.join("checkpoint.bin")).unwrap();
    std::fs::write(ck.join("checkpoint.bin"), &bytes[..bytes.len() / 3]).unwrap();
    let broken = plume(&resumed);
    assert!(!broken.status.success());
    assert!(
        String::from_utf8_lossy(&broken.stderr).contains("truncated or corrupt"),
        "{}",
        String::from_utf8_lossy(&broken.stderr)
    );
}

/// `plume export i8 FILE` gives exactly the i8 copy training wrote beside `FILE`, and refuses
/// to quantise that copy again.
fn exported_i8_matches_training(
    dir: &std::path::Path,
    f32_file: &std::path::Path,
    i8_file: &std::path::Path,
) {
    let exported = dir.join("exported-i8.plume");
    plume_ok(&[
        "export",
        "i8",
        f32_file.to_str().unwrap(),
        "--out",
        exported.to_str().unwrap(),
    ]);
    assert_eq!(
        std::fs::read(&exported).unwrap(),
        std::fs::read(i8_file).unwrap()
    );
    let again = plume(&[
        "export",
        "i8",
        i8_file.to_str().unwrap(),
        "--out",
        exported.to_str().unwrap(),
    ]);
    assert!(!again.status.success());
    assert!(
        String::from_utf8_lossy(&again.stderr).contains("already i8"),
        "{}",
        String::from_utf8_lossy(&again.stderr)
    );
}

#[test]
fn export_i8_refuses_a_dense_alpha_vector_set_and_quantises_a_low_rank_one() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("vectors-i8.plume");
    let refused = plume(&[
        "export",
        "i8",
        concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../fixtures/policies/perseus-isotropic-small-90.plume"
        ),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(!refused.status.success());
    assert!(
        String::from_utf8_lossy(&refused.stderr).contains("no i8 copy"),
        "{}",
        String::from_utf8_lossy(&refused.stderr)
    );
    assert!(!out.exists());

    // The bundled rank-30 set: a quarter of its bytes, and it still searches.
    let low_rank = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../fixtures/policies/perseus-isotropic-small-r30.plume"
    );
    plume_ok(&["export", "i8", low_rank, "--out", out.to_str().unwrap()]);
    let (f32_len, i8_len) = (
        std::fs::metadata(low_rank).unwrap().len(),
        std::fs::metadata(&out).unwrap().len(),
    );
    assert!(i8_len * 3 < f32_len, "{i8_len} bytes against {f32_len}");
    let inspected = plume_ok(&["inspect", out.to_str().unwrap()]);
    let text = String::from_utf8_lossy(&inspected.stdout);
    assert!(text.contains("low-rank-alpha-vectors-i8"), "{text}");
    assert!(
        text.contains("in rank 30 (i8 basis and coefficients)"),
        "{text}"
    );
    let eval = plume_ok(&[
        "eval",
        "--case",
        "isotropic-small",
        "--policy-file",
        out.to_str().unwrap(),
        "--episodes",
        "300",
    ]);
    let report = String::from_utf8_lossy(&eval.stdout);
    let mean_t: f64 = report
        .lines()
        .find_map(|l| l.strip_prefix("Mean T"))
        .and_then(|rest| rest.split_whitespace().next())
        .and_then(|v| v.parse().ok())
        .unwrap_or_else(|| panic!("no Mean T in {report}"));
    // The f32 set gives 13.48 on 20,000 searches; infotaxis 13.78.
    assert!((12.0..15.0).contains(&mean_t), "{report}");
    let again = plume(&[
        "export",
        "i8",
        out.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(!again.status.success());
    assert!(
        String::from_utf8_lossy(&again.stderr).contains("already i8"),
        "{}",
        String::from_utf8_lossy(&again.stderr)
    );
}

/// `plume export symmetric`: an alpha-vector set closed under the y-flip (format version 3,
/// said by `inspect`), that searches; `--none` gives the original bytes back; an `i8` export
/// keeps the flip; a network is refused in one line and nothing is written.
#[test]
fn export_symmetric_closes_a_set_under_the_flip_and_refuses_a_network() {
    let dir = tempfile::tempdir().unwrap();
    let fixture = |name: &str| {
        std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../fixtures/policies")
            .join(name)
    };
    let (flip, back) = (dir.path().join("flip.plume"), dir.path().join("back.plume"));
    let network = fixture("dqn-isotropic-small-32x2.plume");
    let refused = plume(&[
        "export",
        "symmetric",
        network.to_str().unwrap(),
        "--out",
        flip.to_str().unwrap(),
    ]);
    assert!(!refused.status.success());
    let stderr = String::from_utf8_lossy(&refused.stderr);
    assert!(stderr.contains("not an alpha-vector set"), "{stderr}");
    assert_eq!(stderr.trim().lines().count(), 1, "{stderr}");
    assert!(!flip.exists());

    let pruned = fixture("perseus-isotropic-small-90.plume");
    let (pruned, flip_s, back_s) = (
        pruned.to_str().unwrap(),
        flip.to_str().unwrap(),
        back.to_str().unwrap(),
    );
    plume_ok(&["export", "symmetric", pruned, "--out", flip_s]);
    let inspected = plume_ok(&["inspect", flip_s]);
    let text = String::from_utf8_lossy(&inspected.stdout);
    assert!(text.contains("plume policy file v3"), "{text}");
    assert!(text.contains("closed under the y-flip"), "{text}");
    let eval = plume_ok(&[
        "eval",
        "--case",
        "isotropic-small",
        "--policy-file",
        flip_s,
        "--baseline-file",
        pruned,
        "--episodes",
        "300",
        "--json",
    ]);
    let report: serde_json::Value = serde_json::from_slice(&eval.stdout).unwrap();
    // 13.44 on 20,000 searches, 0.155 below the set without the flip (README).
    let mean_t = report["mean_t"].as_f64().unwrap();
    assert!((12.0..15.5).contains(&mean_t), "{report}");
    // The mirrors change decisions: the two policies' searches differ.
    assert!(
        report["baseline"]["difference"].as_f64().unwrap() != 0.0,
        "{report}"
    );
    plume_ok(&["export", "symmetric", flip_s, "--none", "--out", back_s]);
    assert_eq!(
        std::fs::read(&back).unwrap(),
        std::fs::read(pruned).unwrap()
    );

    let low_rank = fixture("perseus-isotropic-small-r30.plume");
    plume_ok(&[
        "export",
        "symmetric",
        low_rank.to_str().unwrap(),
        "--out",
        flip_s,
    ]);
    plume_ok(&["export", "i8", flip_s, "--out", back_s]);
    let inspected = plume_ok(&["inspect", back_s]);
    let text = String::from_utf8_lossy(&inspected.stdout);
    assert!(text.contains("low-rank-alpha-vectors-i8"), "{text}");
    assert!(text.contains("closed under the y-flip"), "{text}");
}

#[test]
fn api_then_dqn_from_its_network_through_the_command_line() {
    let dir = tempfile::tempdir().unwrap();
    let api = dir.path().join("api.plume");
    let run = plume_ok(&[
        "train",
        "api",
        "--case",
        "windy-21x11",
        "--hidden",
        "8,8",
        "--rounds",
        "2",
        "--episodes",
        "20",
        "--measured-steps",
        "50",
        "--bellman-steps",
        "50",
        "--eval-episodes",
        "50",
        "--eval-mode",
        "physical",
        "--out",
        api.to_str().unwrap(),
    ]);
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(stderr.contains("round 1 (along round 0"), "{stderr}");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(api.with_extension("json")).unwrap())
            .unwrap();
    assert_eq!(summary["rounds"].as_array().unwrap().len(), 2);
    assert_eq!(summary["widths"], serde_json::json!([861, 8, 8, 1]));
    assert!(summary["beats_base"].is_boolean());
    exported_i8_matches_training(dir.path(), &api, &dir.path().join("api-i8.plume"));

    // Distilled into a smaller network: round 0 collects along the teacher's searches.
    let student = dir.path().join("student.plume");
    let distil = |extra: &[&str]| {
        let mut args = vec![
            "train",
            "api",
            "--case",
            "windy-21x11",
            "--teacher",
            api.to_str().unwrap(),
            "--hidden",
            "4",
            "--rounds",
            "1",
            "--episodes",
            "10",
            "--measured-steps",
            "50",
            "--bellman-steps",
            "0",
            "--eval-episodes",
            "20",
            "--eval-mode",
            "physical",
            "--out",
            student.to_str().unwrap(),
        ];
        args.extend_from_slice(extra);
        plume(&args)
    };
    let run = distil(&["--successors"]);
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(run.status.success(), "{stderr}");
    assert!(stderr.contains("round 0 (along api.plume"), "{stderr}");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(student.with_extension("json")).unwrap())
            .unwrap();
    assert_eq!(summary["widths"], serde_json::json!([861, 4, 1]));
    assert!(summary["base"].as_str().unwrap().starts_with("the teacher"));
    assert!(summary["beats_base"].is_boolean());
    // Rollouts measure a heuristic, which a teacher replaces.
    assert!(!distil(&["--rollouts"]).status.success());
    // Failure mining, a stricter selection, and no evaluation of the teacher.
    let run = distil(&[
        "--failure-searches",
        "10",
        "--acceptable-failures",
        "3e-4",
        "--no-base-eval",
    ]);
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(run.status.success(), "{stderr}");
    assert!(stderr.contains("not compared with the teacher"), "{stderr}");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(student.with_extension("json")).unwrap())
            .unwrap();
    assert!(summary["base_evaluation"].is_null() && summary["beats_base"].is_null());
    assert_eq!(summary["acceptable_p_fail"], serde_json::json!(3e-4));
    assert!(summary["rounds"][0]["collected"]["mined_failures"].is_u64());
    assert!(!distil(&["--acceptable-failures", "1.5"]).status.success());
    // Quantisation-aware: the rounds evaluate (and select) the i8 copy, which `plume eval`
    // of the i8 output gives again on the same searches; the f32 weights are evaluated too.
    let run = distil(&["--quantisation-aware", "--no-base-eval"]);
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(run.status.success(), "{stderr}");
    assert!(stderr.contains("): i8 copy Mean T"), "{stderr}");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(student.with_extension("json")).unwrap())
            .unwrap();
    assert_eq!(summary["quantisation_aware"], true);
    let selected = &summary["rounds"][0]["evaluation"];
    assert_eq!(&summary["i8"]["evaluation"], selected);
    assert!(summary["f32"]["evaluation"]["mean_t"].is_f64());
    let eval_i8 = |file: &std::path::Path| {
        let out = plume_ok(&[
            "eval",
            "--case",
            "windy-21x11",
            "--policy-file",
            file.to_str().unwrap(),
            "--episodes",
            "20",
            "--seed",
            "1",
            "--mode",
            "physical",
            "--json",
        ]);
        let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        (v["mean_t"].clone(), v["p_fail"].clone())
    };
    assert_eq!(
        eval_i8(&dir.path().join("student-i8.plume")),
        (selected["mean_t"].clone(), selected["p_fail"].clone())
    );

    // DQN goes on from that network (its widths), and refuses another case's file.
    let dqn = dir.path().join("dqn.plume");
    let from = |case: &str| {
        plume(&[
            "train",
            "dqn",
            "--case",
            case,
            "--init",
            api.to_str().unwrap(),
            "--iterations",
            "4",
            "--eval-every",
            "4",
            "--eval-episodes",
            "20",
            "--eval-t-max",
            "60",
            "--quiet",
            "--out",
            dqn.to_str().unwrap(),
        ])
    };
    let ok = from("windy-21x11");
    assert!(
        ok.status.success(),
        "{}",
        String::from_utf8_lossy(&ok.stderr)
    );
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dqn.with_extension("json")).unwrap())
            .unwrap();
    assert_eq!(summary["widths"], serde_json::json!([861, 8, 8, 1]));
    assert_eq!(summary["eval_t_max"], 60);
    let refused = from("isotropic-7x7");
    assert!(!refused.status.success());
    assert!(
        String::from_utf8_lossy(&refused.stderr).contains("made for another case"),
        "{}",
        String::from_utf8_lossy(&refused.stderr)
    );
}

#[test]
fn a_feature_network_through_the_command_line() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("features.plume");
    let run = plume_ok(&[
        "train",
        "features",
        "--case",
        "windy-21x11",
        "--hidden",
        "8,8",
        "--rounds",
        "2",
        "--episodes",
        "30",
        "--sweeps",
        "2",
        "--sweep-steps",
        "50",
        "--successors",
        "--eval-episodes",
        "50",
        "--eval-t-max",
        "200",
        "--out",
        out.to_str().unwrap(),
    ]);
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(stderr.contains("round 1 (along round 0"), "{stderr}");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.with_extension("json")).unwrap())
            .unwrap();
    assert_eq!(summary["rounds"].as_array().unwrap().len(), 2);
    assert_eq!(summary["features"], "moments");
    // 8 features, two hidden layers of 8, one output.
    assert_eq!(summary["parameters"], 8 * 8 + 8 + 8 * 8 + 8 + 8 + 1);
    let i8_file = dir.path().join("features-i8.plume");
    exported_i8_matches_training(dir.path(), &out, &i8_file);
    let inspect = plume_ok(&["inspect", out.to_str().unwrap()]);
    let text = String::from_utf8_lossy(&inspect.stdout);
    assert!(
        text.contains("feature-network") && text.contains("moments"),
        "{text}"
    );
    for file in [&out, &i8_file] {
        let eval = plume_ok(&[
            "eval",
            "--case",
            "windy-21x11",
            "--policy-file",
            file.to_str().unwrap(),
            "--episodes",
            "20",
            "--json",
        ]);
        let report: serde_json::Value = serde_json::from_slice(&eval.stdout).unwrap();
        assert!(report["mean_t"].as_f64().unwrap() > 0.0);
    }
    // A feature network has no averaging to drop.
    let refused = plume(&[
        "eval",
        "--case",
        "windy-21x11",
        "--policy-file",
        out.to_str().unwrap(),
        "--no-averaging",
    ]);
    assert!(!refused.status.success());
}

#[test]
fn a_policy_search_through_the_command_line() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("search.plume");
    let run = plume_ok(&[
        "train",
        "search",
        "--case",
        "windy-21x11",
        "--generations",
        "2",
        "--population",
        "2",
        "--elite",
        "2",
        "--episodes",
        "30",
        "--eval-episodes",
        "40",
        "--eval-t-max",
        "200",
        "--out",
        out.to_str().unwrap(),
    ]);
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(stderr.contains("generation 1 candidate 5"), "{stderr}");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.with_extension("json")).unwrap())
            .unwrap();
    assert_eq!(summary["candidates"].as_array().unwrap().len(), 6);
    // A linear network: 8 weights and a bias.
    assert_eq!(summary["parameters"], 9);
    assert!(summary["beats_base"].is_boolean());
    assert!(dir.path().join("search-i8.plume").exists());
    let inspect = plume_ok(&["inspect", out.to_str().unwrap()]);
    assert!(String::from_utf8_lossy(&inspect.stdout).contains("8-1 (f32 weights)"));
    // The elite cannot exceed what a generation evaluates.
    let refused = plume(&[
        "train",
        "search",
        "--case",
        "windy-21x11",
        "--population",
        "2",
        "--elite",
        "4",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(!refused.status.success());
    assert!(String::from_utf8_lossy(&refused.stderr).contains("elite"));
    // A heuristic that is no feature's lookahead has no value to start from.
    let refused = plume(&[
        "train",
        "search",
        "--case",
        "windy-21x11",
        "--base",
        "greedy",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(!refused.status.success());
    let stderr = String::from_utf8_lossy(&refused.stderr);
    assert!(stderr.contains("--base greedy"), "{stderr}");
}

#[test]
fn a_policy_search_from_weighted_space_aware_infotaxis() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("search.plume");
    let search = |weights: &str, extra: &[&str]| {
        let mut args = vec![
            "train",
            "search",
            "--case",
            "windy-21x11",
            "--generations",
            "1",
            "--population",
            "1",
            "--elite",
            "1",
            "--episodes",
            "20",
            "--eval-episodes",
            "30",
            "--space-aware-weights",
            weights,
            "--out",
            out.to_str().unwrap(),
        ];
        args.extend_from_slice(extra);
        plume(&args)
    };
    let run = search("2,1,0.5,-0.25", &[]);
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.with_extension("json")).unwrap())
            .unwrap();
    assert_eq!(summary["features"], "weighted-moments");
    assert_eq!(summary["space_aware_weights"]["upwind"], 2.0);
    assert_eq!(summary["space_aware_weights"]["offset"], -0.25);
    let inspect = plume_ok(&["inspect", out.to_str().unwrap()]);
    let text = String::from_utf8_lossy(&inspect.stdout);
    assert!(text.contains("weighted-moments"), "{text}");
    assert!(
        text.contains("log2(2 D_up + 1 D_down + D_across + 0.5 2^(H-1) - 0.25)"),
        "{text}"
    );
    // The written file is what the search evaluated.
    let evaluate = |seed: &str| -> serde_json::Value {
        let eval = plume_ok(&[
            "eval",
            "--case",
            "windy-21x11",
            "--policy-file",
            out.to_str().unwrap(),
            "--episodes",
            "30",
            "--seed",
            seed,
            "--json",
            "--quiet",
        ]);
        serde_json::from_slice(&eval.stdout).unwrap()
    };
    let eval = evaluate(&summary["eval_seed"].to_string());
    let best = summary["best"].as_u64().unwrap() as usize;
    assert_eq!(
        eval["mean_t"],
        summary["candidates"][best]["evaluation"]["mean_t"]
    );
    for (weights, extra, why) in [
        ("2,1,0.5", &[][..], "four numbers"),
        ("2,-1,0.5,0", &[][..], "weight"),
        (
            "2,1,0.5,0",
            &["--base", "infotaxis"][..],
            "--base space-aware-infotaxis",
        ),
    ] {
        let refused = search(weights, extra);
        assert!(!refused.status.success(), "{weights}");
        let stderr = String::from_utf8_lossy(&refused.stderr);
        assert!(stderr.contains(why), "{weights}: {stderr}");
    }

    // The weights searched too, and a final selection on other searches (seed 3).
    let run = search(
        "2,1,0.5,-0.25",
        &[
            "--sigma-weights",
            "0.3",
            "--sigma-offset",
            "0.2",
            "--final-candidates",
            "2",
            "--final-episodes",
            "30",
        ],
    );
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.with_extension("json")).unwrap())
            .unwrap();
    let candidates = summary["candidates"].as_array().unwrap();
    assert_eq!(candidates.len(), 2);
    // Candidate 0 is the mean, at the starting weights; the draw is elsewhere.
    assert_eq!(candidates[0]["space_aware_weights"]["upwind"], 2.0);
    assert!(
        candidates[1..]
            .iter()
            .all(|c| c["space_aware_weights"]["upwind"] != 2.0),
        "{candidates:?}"
    );
    let finals = summary["final_selection"]["candidates"].as_array().unwrap();
    assert!(!finals.is_empty() && finals.len() <= 2, "{finals:?}");
    assert_eq!(summary["best"], finals[0][0]);
    // The file is the final selection's best, with its weights, as evaluated there.
    let best = summary["best"].as_u64().unwrap() as usize;
    assert_eq!(
        summary["space_aware_weights"],
        candidates[best]["space_aware_weights"]
    );
    let eval = evaluate("3");
    assert_eq!(eval["mean_t"], finals[0][1]["mean_t"]);
    assert_eq!(eval["mean_t"], summary["f32"]["final_evaluation"]["mean_t"]);
    // Its i8 copy's figures are on the same final searches.
    assert!(summary["i8"]["final_evaluation"]["mean_t"].is_number());
    let refused = plume(&[
        "train",
        "search",
        "--case",
        "windy-21x11",
        "--base",
        "infotaxis",
        "--sigma-weights",
        "0.3",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(!refused.status.success());
    let stderr = String::from_utf8_lossy(&refused.stderr);
    assert!(stderr.contains("--base space-aware-infotaxis"), "{stderr}");
}

#[test]
fn dqn_stops_within_its_budget_and_checkpoints_compactly() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("net.plume");
    let ck = dir.path().join("ck");
    let args = |extra: &[&str]| -> Vec<String> {
        [
            "train",
            "dqn",
            "--case",
            "isotropic-7x7",
            "--eval-every",
            "1000",
            "--eval-episodes",
            "50",
            "--quiet",
            "--out",
            out.to_str().unwrap(),
            "--checkpoint-dir",
            ck.to_str().unwrap(),
        ]
        .iter()
        .map(|s| s.to_string())
        .chain(extra.iter().map(|s| s.to_string()))
        .collect()
    };
    let run = |extra: &[&str]| {
        let a = args(extra);
        plume_ok(&a.iter().map(String::as_str).collect::<Vec<_>>())
    };
    // A budget of 1.2 s stops a run of a million iterations, evaluated and checkpointed.
    let started = std::time::Instant::now();
    let stopped = run(&[
        "--hidden",
        "16,16",
        "--iterations",
        "1000000",
        "--max-minutes",
        "0.02",
    ]);
    assert!(started.elapsed().as_secs_f64() < 30.0);
    let stderr = String::from_utf8_lossy(&stopped.stderr);
    assert!(stderr.contains("go on with --resume"), "{stderr}");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.with_extension("json")).unwrap())
            .unwrap();
    let done = summary["iterations"].as_u64().unwrap();
    assert!(done > 0 && done < 1_000_000, "{done}");
    let full = std::fs::metadata(ck.join("checkpoint.bin")).unwrap().len();

    // Rewritten without the replay memory, it is smaller and resumes.
    let done_s = done.to_string();
    run(&[
        "--resume",
        ck.to_str().unwrap(),
        "--iterations",
        &done_s,
        "--compact-checkpoint",
    ]);
    let compact = std::fs::metadata(ck.join("checkpoint.bin")).unwrap().len();
    assert!(compact < full / 2, "compact {compact} bytes, full {full}");
    // Without a directory to write it to, the flag is refused rather than ignored.
    let refused = plume(&[
        "train",
        "dqn",
        "--case",
        "isotropic-7x7",
        "--iterations",
        "1",
        "--compact-checkpoint",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(!refused.status.success());
    assert!(String::from_utf8_lossy(&refused.stderr).contains("needs --checkpoint-dir"));
    let more = (done + 3).to_string();
    run(&["--resume", ck.to_str().unwrap(), "--iterations", &more]);
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.with_extension("json")).unwrap())
            .unwrap();
    assert_eq!(summary["iterations"].as_u64().unwrap(), done + 3);
}

/// `--learning-rate-decay` and `--average-over` through the command line: recorded in OUT.json,
/// kept by the checkpoint (a resume with them is refused as any hyperparameter is), and the
/// written network is the evaluated one (its `plume eval` gives the run's figure).
#[test]
fn dqn_with_a_decaying_rate_and_averaged_weights_through_the_command_line() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("net.plume");
    let ck = dir.path().join("ck");
    let (out_s, ck_s) = (out.to_str().unwrap(), ck.to_str().unwrap());
    let common = dqn_on_7x7(out_s);
    let args = |extra: &[&'static str]| -> Vec<&str> {
        common
            .iter()
            .copied()
            .chain(extra.iter().copied())
            .collect()
    };
    let mut first = args(&[
        "--hidden",
        "16,16",
        "--iterations",
        "20",
        "--learning-rate-decay",
        "15",
        "--average-over",
        "8",
    ]);
    first.extend(["--checkpoint-dir", ck_s]);
    plume_ok(&first);
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.with_extension("json")).unwrap())
            .unwrap();
    let smoothing = &summary["smoothing"];
    assert_eq!(smoothing["average_over"], 8);
    assert_eq!(smoothing["learning_rate_decay"], 15.0);
    // The default floor: a tenth of the case's learning rate (1e-3 on custom cases).
    assert!((smoothing["learning_rate_floor"].as_f64().unwrap() - 1e-4).abs() < 1e-9);
    let evaluated = summary["f32"]["evaluation"]["mean_t"].as_f64().unwrap();
    let eval = plume_ok(&[
        "eval",
        "--case",
        "isotropic-7x7",
        "--policy-file",
        out_s,
        "--episodes",
        "100",
        "--seed",
        "1",
        "--json",
    ]);
    let report: serde_json::Value = serde_json::from_slice(&eval.stdout).unwrap();
    assert!(
        (report["mean_t"].as_f64().unwrap() - evaluated).abs() < 1e-9,
        "the written network is the evaluated one: {report} against {evaluated}"
    );

    let mut resumed = args(&["--iterations", "30"]);
    resumed.extend(["--resume", ck_s]);
    let mut refused = resumed.clone();
    refused.extend(["--average-over", "4"]);
    let refused = plume(&refused);
    assert!(!refused.status.success());
    assert!(String::from_utf8_lossy(&refused.stderr).contains("checkpoint's hyperparameters"));
    plume_ok(&resumed);
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.with_extension("json")).unwrap())
            .unwrap();
    assert_eq!(summary["iterations"], 30);
    assert_eq!(summary["smoothing"]["average_over"], 8);

    // A floor without a decay, or a floor above the rate, is refused in one line.
    for extra in [
        &["--learning-rate-floor", "1e-4"][..],
        &["--learning-rate-decay", "10", "--learning-rate-floor", "1"][..],
    ] {
        let mut bad = args(&["--iterations", "1"]);
        bad.extend(extra);
        let refused = plume(&bad);
        assert!(!refused.status.success());
        let stderr = String::from_utf8_lossy(&refused.stderr);
        assert!(
            stderr.contains("learning-rate-decay") || stderr.contains("floor"),
            "{stderr}"
        );
    }
}

#[test]
fn bench_train_prints_figures() {
    let out = plume_ok(&[
        "bench",
        "train",
        "--case",
        "isotropic-7x7",
        "--hidden",
        "16,16",
        "--iterations",
        "2",
        "--threads",
        "1",
    ]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.contains("GD steps/s") && text.contains("baseline"),
        "{text}"
    );
    let row = text.lines().find(|l| l.starts_with("16,16")).expect(&text);
    assert_eq!(row.split_whitespace().count(), 7, "{row}");
}

/// A real full disk: a 512 KB tmpfs, filled, in a private mount namespace (`unshare --mount`,
/// as root or in a user namespace), where every command that writes a file is run over an
/// existing output. Each must fail with one clear line, keep the old file byte for byte, and
/// leave no temporary file behind.
#[test]
fn a_full_disk_keeps_the_old_outputs_and_leaves_nothing_behind() {
    let dir = tempfile::tempdir().unwrap();
    let disk = dir.path().join("disk");
    let report = dir.path().join("report");
    std::fs::create_dir_all(&disk).unwrap();
    std::fs::create_dir_all(&report).unwrap();
    let policy_xml = dir.path().join("qmdp.policy");
    std::fs::write(&policy_xml, qmdp_policy_for_isotropic_small()).unwrap();
    let h5 = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../fixtures/reference/otto-zoo/zoo_model_2_1_4.h5"
    );
    let commands = [
        (
            "case.pomdp",
            "export pomdp --case isotropic-small --discount 0.98 --out",
        ),
        (
            "zoo.plume",
            &format!("import otto-keras {h5} --case isotropic-zoo-r4 --out") as &str,
        ),
        (
            "qmdp.plume",
            &format!(
                "import sarsop {} --case isotropic-small --out",
                policy_xml.display()
            ),
        ),
        (
            "eval.png",
            "eval --case isotropic-7x7 --policy infotaxis --episodes 20 --plot",
        ),
    ];
    let plume = env!("CARGO_BIN_EXE_plume");
    let mut script = format!(
        "set -e; D={disk}; R={report}\n\
         mount -t tmpfs -o size=512k tmpfs \"$D\"\n",
        disk = disk.display(),
        report = report.display()
    );
    for (file, _) in &commands {
        script += &format!("printf 'old {file}' > \"$D/{file}\"\n");
    }
    // Fill the disk: dd stops at ENOSPC.
    script += "dd if=/dev/zero of=\"$D/filler\" bs=4k 2>/dev/null || true\n";
    for (i, (file, args)) in commands.iter().enumerate() {
        script += &format!(
            "if {plume} {args} \"$D/{file}\" 2> \"$R/{i}.err\"; then echo 0 > \"$R/{i}.rc\"; \
             else echo $? > \"$R/{i}.rc\"; fi\n"
        );
    }
    script += "ls -A \"$D\" > \"$R/listing\"\n";
    for (file, _) in &commands {
        script += &format!("cp \"$D/{file}\" \"$R/{file}\"\n");
    }
    let out = Command::new("timeout")
        .args(["300", "unshare", "--map-root-user", "--mount", "sh", "-c"])
        .arg(&script)
        .output()
        .expect("unshare (util-linux; root, or unprivileged user namespaces)");
    assert!(
        out.status.success(),
        "the namespace script failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    for (i, (file, args)) in commands.iter().enumerate() {
        let rc = std::fs::read_to_string(report.join(format!("{i}.rc"))).unwrap();
        let err = std::fs::read_to_string(report.join(format!("{i}.err"))).unwrap();
        assert_ne!(rc.trim(), "0", "plume {args} succeeded on a full disk");
        assert_eq!(err.lines().count(), 1, "plume {args}: {err}");
        assert!(
            err.starts_with("plume: error: ") && err.contains("No space left on device"),
            "plume {args}: {err}"
        );
        assert_eq!(
            std::fs::read_to_string(report.join(file)).unwrap(),
            format!("old {file}"),
            "plume {args} damaged the file it replaces"
        );
    }
    let mut listing: Vec<String> = std::fs::read_to_string(report.join("listing"))
        .unwrap()
        .lines()
        .map(str::to_owned)
        .collect();
    listing.sort();
    let mut expected: Vec<String> = commands.iter().map(|(f, _)| f.to_string()).collect();
    expected.push("filler".into());
    expected.sort();
    assert_eq!(listing, expected, "a temporary or probe file was left");
}

/// `eval --shard I/N --out PART` then `merge`: the whole run's report (all but the timing), and
/// every way a set of parts can be wrong refused, naming the part.
#[test]
fn sharded_eval_merges_into_the_whole_run_and_bad_parts_are_named() {
    let dir = tempfile::tempdir().unwrap();
    let part = |i: usize| dir.path().join(format!("part-{i}.json"));
    let eval_seed = |seed: &str, extra: &[&str]| {
        let mut args = vec![
            "eval",
            "--case",
            "isotropic-small",
            "--policy",
            "infotaxis",
            "--episodes",
            "90",
            "--seed",
            seed,
            "--quiet",
            "--json",
        ];
        args.extend_from_slice(extra);
        plume(&args)
    };
    let eval = |extra: &[&str]| eval_seed("3", extra);
    let run_shard = |i: usize, seed: &str| {
        let shard = format!("{i}/3");
        let out = part(i);
        let out = out.to_str().unwrap();
        let status = eval_seed(seed, &["--shard", &shard, "--out", out]);
        assert!(
            status.status.success(),
            "{}",
            String::from_utf8_lossy(&status.stderr)
        );
    };
    for i in 0..3 {
        run_shard(i, "3");
    }
    let paths: Vec<String> = (0..3).map(|i| part(i).display().to_string()).collect();
    let merge = |parts: &[&str]| {
        let mut args = vec!["merge", "--json"];
        args.extend_from_slice(parts);
        plume(&args)
    };
    let p: Vec<&str> = paths.iter().map(String::as_str).collect();
    let merged = merge(&[p[2], p[0], p[1]]);
    assert!(
        merged.status.success(),
        "{}",
        String::from_utf8_lossy(&merged.stderr)
    );
    let whole = eval(&[]);
    let mut merged: serde_json::Value = serde_json::from_slice(&merged.stdout).unwrap();
    let mut whole: serde_json::Value = serde_json::from_slice(&whole.stdout).unwrap();
    for report in [&mut merged, &mut whole] {
        let object = report.as_object_mut().unwrap();
        object.remove("wall_s").unwrap();
        object.remove("episodes_per_s").unwrap();
    }
    assert_eq!(merged, whole);

    let refused = |parts: &[&str], needle: &str| {
        let out = merge(parts);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "merged {parts:?}");
        assert!(stderr.contains(needle), "expected {needle:?} in: {stderr}");
        assert_eq!(stderr.lines().count(), 1, "{stderr}");
    };
    refused(
        &[p[0], p[2]],
        "1 of 3 shards missing: 1/3 (episodes 30..60)",
    );
    refused(&[p[0], p[1], p[1], p[2]], "are both shard 1/3");
    // A shard of another run (another seed) is named.
    std::fs::rename(part(1), dir.path().join("kept.json")).unwrap();
    run_shard(1, "4");
    refused(&[p[0], p[1], p[2]], &format!("{}: seed 4 where", p[1]));
    // A part cut short (as a file copied while written would be) is not taken for one.
    let bytes = std::fs::read(dir.path().join("kept.json")).unwrap();
    std::fs::write(part(1), &bytes[..bytes.len() / 2]).unwrap();
    refused(&[p[0], p[1], p[2]], &format!("{} is not a part file", p[1]));
    // Rerunning only the failed task completes the merge.
    run_shard(1, "3");
    assert!(merge(&[p[0], p[1], p[2]]).status.success());
    // --shard without --out, and a shard out of range, are refused before any episode.
    assert!(!eval(&["--shard", "1/3"]).status.success());
    let out = eval(&["--shard", "3/3", "--out", p[0]]);
    assert!(String::from_utf8_lossy(&out.stderr).contains("index runs from 0 to N-1"));
}

/// `sweep plan`, `sweep run` per task, `sweep collect`: a failed task leaves no manifest and is
/// named, rerunning the others completes the ranking, and the tables rank by Mean T.
#[test]
fn a_sweep_runs_task_by_task_and_ranks_what_finished() {
    let dir = tempfile::tempdir().unwrap();
    let sweep = dir.path().join("sweep");
    let sweep_s = sweep.to_str().unwrap();
    plume_ok(&[
        "sweep",
        "plan",
        "--dir",
        sweep_s,
        "--vary",
        "seed=0,1",
        "--vary",
        "eval-episodes=100,0",
        "--rank-episodes",
        "200",
        "--",
        "train",
        "perseus",
        "--case",
        "isotropic-7x7",
        "--beliefs",
        "200",
        "--stages",
        "3",
        "--threads",
        "1",
    ]);
    // Tasks 1 and 3 ask for 0 evaluation episodes, which the trainer refuses.
    for task in 0..4 {
        let out = plume(&["sweep", "run", sweep_s, "--task", &task.to_string()]);
        assert_eq!(out.status.success(), task % 2 == 0, "task {task}");
        if task % 2 == 1 {
            let stderr = String::from_utf8_lossy(&out.stderr);
            assert!(stderr.contains("train.log"), "{stderr}");
        }
    }
    let missing = plume_ok(&["sweep", "collect", sweep_s, "--missing"]);
    assert_eq!(String::from_utf8_lossy(&missing.stdout).trim(), "1,3");
    let out = plume(&["sweep", "collect", sweep_s]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("tasks 1, 3"));
    let csv = dir.path().join("ranked.csv");
    let md = dir.path().join("ranked.md");
    plume_ok(&[
        "sweep",
        "collect",
        sweep_s,
        "--partial",
        "--csv",
        csv.to_str().unwrap(),
        "--markdown",
        md.to_str().unwrap(),
    ]);
    let csv = std::fs::read_to_string(&csv).unwrap();
    let lines: Vec<&str> = csv.lines().collect();
    assert_eq!(
        lines[0],
        "rank,task,seed,eval-episodes,mean_t,mean_t_stderr,p_fail,training_s,policy"
    );
    assert_eq!(lines.len(), 3, "{csv}");
    let mean = |line: &str| line.split(',').nth(4).unwrap().parse::<f64>().unwrap();
    assert!(mean(lines[1]) <= mean(lines[2]), "{csv}");
    assert!(
        std::fs::read_to_string(&md)
            .unwrap()
            .contains("2 of 4 runs finished")
    );
    // A task out of range, and a plan over another sweep's directory, are refused.
    assert!(
        !plume(&["sweep", "run", sweep_s, "--task", "4"])
            .status
            .success()
    );
    let again = plume(&[
        "sweep",
        "plan",
        "--dir",
        sweep_s,
        "--vary",
        "seed=5",
        "--",
        "train",
        "perseus",
        "--case",
        "isotropic-7x7",
    ]);
    assert!(String::from_utf8_lossy(&again.stderr).contains("holds another sweep"));
}
