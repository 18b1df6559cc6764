//! The DQN trainer on the 7x7 test case: it learns, it resumes bit for bit, its result does not
//! depend on the number of threads, and what it exports is what the runtime executes.

use plume_host::case::GivenCase;
use plume_host::policy::Tables;
use plume_runtime::belief::Belief;
use plume_runtime::case::{NamedCase, Preset};
use plume_runtime::file::{PolicyFile, WeightType};
use plume_runtime::grid::Symmetry;
use plume_runtime::policy::ValueNetwork;
use plume_runtime::prior::initial_belief;
use plume_trainer::dqn::lookahead::{Lookahead, Scratch, State};
use plume_trainer::dqn::mlp::{Activations, Inputs};
use plume_trainer::dqn::train::{Clock, Hyperparameters, Smoothing, Trainer};
use plume_trainer::io::policy_file::write_network;

/// Small and fast: a 32-32 network, half the paper's data per iteration.
fn hyperparameters() -> Hyperparameters {
    let mut h = Hyperparameters::paper(&GivenCase::named(NamedCase::Isotropic7x7));
    h.hidden = vec![32, 32];
    h.transitions = 96;
    h.gd_steps = 6;
    h.memory = 500;
    h.seed = 3;
    h
}

fn run(trainer: &mut Trainer, look: &Lookahead<'_>, iterations: u64) {
    let clock = Clock::start();
    for _ in 0..iterations {
        trainer.iterate(look, &clock).unwrap();
    }
}

fn pool(threads: usize) -> rayon::ThreadPool {
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap()
}

/// What must match between two runs: everything but wall-clock times.
fn trajectory(t: &Trainer) -> (Vec<f32>, Vec<(u64, u64, u64)>) {
    let records = t
        .records()
        .iter()
        .map(|r| (r.iteration, r.loss.to_bits(), r.episodes))
        .collect();
    (t.net().params().to_vec(), records)
}

#[test]
fn loss_falls_and_resume_is_bit_exact_whatever_the_threads() {
    let case = NamedCase::Isotropic7x7.case();
    let tables = Tables::<f64>::new(&case).unwrap();
    let look = Lookahead::new(case, tables.likelihood());

    let mut straight = Trainer::new(
        &GivenCase::named(NamedCase::Isotropic7x7),
        hyperparameters(),
    )
    .unwrap();
    pool(2).install(|| run(&mut straight, &look, 120));
    let losses: Vec<f64> = straight.records().iter().map(|r| r.loss).collect();
    let mean = |s: &[f64]| s.iter().sum::<f64>() / s.len() as f64;
    let (first, last) = (mean(&losses[..10]), mean(&losses[110..]));
    assert!(
        last < 0.6 * first,
        "the loss should fall: {first:.4} over the first 10 iterations, {last:.4} over the last"
    );

    // 70 iterations, a checkpoint through bytes, 50 more on one thread.
    let mut resumed = Trainer::new(
        &GivenCase::named(NamedCase::Isotropic7x7),
        hyperparameters(),
    )
    .unwrap();
    pool(2).install(|| run(&mut resumed, &look, 70));
    let bytes = resumed.to_bytes().unwrap();
    let mut resumed = Trainer::from_bytes(&bytes, &case).unwrap();
    pool(1).install(|| run(&mut resumed, &look, 50));
    assert_eq!(resumed.iteration(), 120);
    assert_eq!(trajectory(&resumed), trajectory(&straight));
}

#[test]
fn corrupt_checkpoints_are_refused() {
    let case = NamedCase::Isotropic7x7.case();
    let trainer = Trainer::new(
        &GivenCase::named(NamedCase::Isotropic7x7),
        hyperparameters(),
    )
    .unwrap();
    let bytes = trainer.to_bytes().unwrap();
    let truncated = Trainer::from_bytes(&bytes[..bytes.len() / 2], &case).unwrap_err();
    assert!(
        format!("{truncated:#}").contains("truncated or corrupt"),
        "{truncated:#}"
    );
    let foreign = Trainer::from_bytes(b"not a checkpoint", &case).unwrap_err();
    assert!(format!("{foreign:#}").contains("not a plume DQN checkpoint"));
    let other = NamedCase::Paper(Preset::IsotropicSmall).case();
    let wrong_case = Trainer::from_bytes(&bytes, &other).unwrap_err();
    assert!(
        format!("{wrong_case:#}").contains("different case"),
        "{wrong_case:#}"
    );
    assert!(Trainer::from_bytes(&bytes, &case).is_ok());
}

#[test]
fn exported_network_decides_as_trained() {
    let case = NamedCase::Isotropic7x7.case();
    let tables = Tables::<f64>::new(&case).unwrap();
    let lik = tables.likelihood();
    let look = Lookahead::new(case, lik);
    let mut trainer = Trainer::new(
        &GivenCase::named(NamedCase::Isotropic7x7),
        hyperparameters(),
    )
    .unwrap();
    pool(2).install(|| run(&mut trainer, &look, 30));
    let net = trainer.net();

    // A belief some steps into a search.
    let mut storage = vec![0.0; case.grid().cells()];
    let mut belief = initial_belief(&case, &lik, 1, &mut storage).unwrap();
    let path = [(3u16, 2u16, 0usize), (3, 1, 1), (4, 1, 0)];
    for &(x, y, h) in &path {
        belief
            .observe(&lik, plume_runtime::grid::Cell::new(x, y), h)
            .unwrap();
    }
    let state = State {
        probs: belief.probabilities().to_vec(),
        agent: belief.agent(),
    };
    let (slots, n) = (look.slots(), look.window_len());
    let mut x = vec![0.0f32; slots * n];
    let mut starts = vec![0; slots];
    let mut p = vec![0.0; slots];
    look.write_successors(&state, &mut x, &mut starts, &mut p, &mut Scratch::default())
        .unwrap();
    let inputs = Inputs {
        values: &x,
        width: n,
        starts: &starts,
    };
    let trained_q = look.q_values(&p, net.forward(inputs, &mut Activations::default()));

    for (weights, tolerance) in [(WeightType::F32, 1e-4), (WeightType::I8, 0.05)] {
        let bytes = write_network(&case, &net.to_network(Symmetry::None), weights).unwrap();
        let file = PolicyFile::parse(&bytes).unwrap();
        let mut scratch = vec![0.0f32; ValueNetwork::<f64>::scratch_len(&file).unwrap()];
        let mut policy = ValueNetwork::new(&file, lik, &mut scratch).unwrap();
        let mut copy = state.probs.clone();
        let view = Belief::from_storage_checked(case.grid(), state.agent, &mut copy).unwrap();
        let runtime_q = policy.q_values(&view).unwrap();
        for (a, b) in trained_q.iter().zip(&runtime_q) {
            assert!(
                (a - b).abs() <= tolerance * a.abs().max(1.0),
                "{weights:?}: trainer Q {trained_q:?}, runtime Q {runtime_q:?}"
            );
        }
    }
    // The file the trainer writes averages over the square's group, as the paper evaluates.
    let bytes = Trainer::policy_file(net, &case, WeightType::F32).unwrap();
    let file = PolicyFile::parse(&bytes).unwrap();
    assert_eq!(file.network().unwrap().symmetry(), Symmetry::D4);
}

/// The L2 distance between two networks' parameters.
fn distance(a: &[f32], b: &[f32]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| f64::from(x - y).powi(2))
        .sum::<f64>()
        .sqrt()
}

/// Learning-rate decay and weight averaging: the average is what the run evaluates, a
/// decayed rate takes smaller steps, and the schedule and the average travel in the
/// checkpoint (a resumed run goes on bit for bit).
#[test]
fn a_smoothed_run_averages_decays_and_resumes_bit_exact() {
    let case = NamedCase::Isotropic7x7.case();
    let given = GivenCase::named(NamedCase::Isotropic7x7);
    let tables = Tables::<f64>::new(&case).unwrap();
    let look = Lookahead::new(case, tables.likelihood());
    let smoothing = Smoothing {
        learning_rate_decay: Some(20.0),
        learning_rate_floor: hyperparameters().learning_rate / 20.0,
        average_over: Some(10),
    };
    let smoothed = || {
        Trainer::new(&given, hyperparameters())
            .unwrap()
            .smoothed(smoothing.clone())
            .unwrap()
    };

    // The evaluated network is the plain mean of the learning network after each of the
    // first 10 iterations, then their exponential average.
    let mut averaging = Trainer::new(&given, hyperparameters())
        .unwrap()
        .smoothed(Smoothing {
            average_over: Some(10),
            ..Smoothing::default()
        })
        .unwrap();
    let mut expected: Vec<f64> = Vec::new();
    pool(2).install(|| {
        for k in 1..=25u32 {
            run(&mut averaging, &look, 1);
            let net = averaging.net().params();
            if expected.is_empty() {
                expected = net.iter().map(|&w| f64::from(w)).collect();
            } else {
                let weight = 1.0 / f64::from(k.min(10));
                for (e, &w) in expected.iter_mut().zip(net) {
                    *e += weight * (f64::from(w) - *e);
                }
            }
        }
    });
    let averaged = averaging.evaluated_net().params();
    assert_ne!(averaging.net(), averaging.evaluated_net());
    for (j, (&a, &e)) in averaged.iter().zip(&expected).enumerate() {
        assert!(
            (f64::from(a) - e).abs() < 1e-5,
            "parameter {j}: {a} against {e}"
        );
    }

    // Both, with snapshots of the learning network every 10 iterations.
    let mut straight = smoothed();
    let mut snapshots = Vec::new();
    pool(2).install(|| {
        for _ in 0..8 {
            run(&mut straight, &look, 10);
            snapshots.push(straight.net().params().to_vec());
        }
    });

    // The learning rate at its floor (a twentieth) from about iteration 60: the last 20
    // iterations move the network far less than those of a run at a constant rate.
    let mut constant = Trainer::new(&given, hyperparameters()).unwrap();
    let mut at_60 = Vec::new();
    pool(2).install(|| {
        run(&mut constant, &look, 60);
        at_60 = constant.net().params().to_vec();
        run(&mut constant, &look, 20);
    });
    let (decayed_step, constant_step) = (
        distance(&snapshots[5], &snapshots[7]),
        distance(&at_60, constant.net().params()),
    );
    assert!(
        decayed_step < 0.3 * constant_step,
        "iterations 60 to 80 moved the network {decayed_step:.4} at the decayed rate, \
         {constant_step:.4} at the constant one"
    );

    // 50 iterations, a checkpoint through bytes (compact or not, the average goes with it),
    // 30 more on one thread.
    let mut resumed = smoothed();
    pool(2).install(|| run(&mut resumed, &look, 50));
    let bytes = resumed.to_bytes().unwrap();
    let compact = Trainer::from_bytes(&resumed.compact().to_bytes().unwrap(), &case).unwrap();
    assert_eq!(compact.evaluated_net(), resumed.evaluated_net());
    assert_eq!(compact.smoothing(), &smoothing);
    // The checkpoint ends with the average's last weight: a damaged average is refused, not
    // evaluated.
    let mut damaged = bytes.clone();
    let at = damaged.len() - 4;
    damaged[at..at + 4].copy_from_slice(&f32::NAN.to_le_bytes());
    let refused = Trainer::from_bytes(&damaged, &case).unwrap_err();
    assert!(format!("{refused:#}").contains("non-finite"), "{refused:#}");
    let mut resumed = Trainer::from_bytes(&bytes, &case).unwrap();
    pool(1).install(|| run(&mut resumed, &look, 30));
    assert_eq!(trajectory(&resumed), trajectory(&straight));
    assert_eq!(resumed.evaluated_net(), straight.evaluated_net());

    // A schedule is set before the run starts, and refused if it cannot train.
    assert!(resumed.clone().smoothed(Smoothing::default()).is_err());
    let floor_above = Smoothing {
        learning_rate_floor: 1.0,
        ..smoothing
    };
    assert!(
        Trainer::new(&given, hyperparameters())
            .unwrap()
            .smoothed(floor_above)
            .is_err()
    );
}
