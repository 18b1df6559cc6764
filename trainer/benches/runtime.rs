//! Runtime kernels per preset, in f32 and f64: one in-place belief update, one infotaxis
//! decision, one space-aware infotaxis decision and one two-step infotaxis decision
//! (`policy::TwoStep`, about `4·H + 1` infotaxis decisions), on a belief a few steps into a
//! search.
//! Run: `cargo bench -p plume-trainer --bench runtime`.

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use plume_host::policy::Tables;
use plume_runtime::Real;
use plume_runtime::case::Preset;
use plume_runtime::grid::Action;
use plume_runtime::policy::{Infotaxis, OneStep, Policy, SpaceAwareInfotaxis, TwoStep};
use plume_runtime::prior::initial_belief;

fn bench_preset<T: Real>(c: &mut Criterion, preset: Preset) {
    let case = preset.case();
    let tables = Tables::<T>::new(&case).unwrap();
    let lik = tables.likelihood();
    let mut storage = vec![T::ZERO; case.grid().cells()];
    let mut belief = initial_belief(&case, &lik, 1, &mut storage).unwrap();
    // A few steps upwind / sideways with no hits: a typical early-search belief.
    for action in [
        Action::XMinus,
        Action::XMinus,
        Action::YPlus,
        Action::XMinus,
    ] {
        let cell = case.grid().step_or_stay(belief.agent(), action);
        belief.observe(&lik, cell, 0).unwrap();
    }
    let id = |what: &str| format!("{what}/{}/{}", preset.name(), T::NAME);

    let mut scratch = vec![T::ZERO; case.grid().cells()];
    let mut infotaxis = Infotaxis::new(lik, &mut scratch).unwrap();
    c.bench_function(&id("infotaxis_decision"), |b| {
        b.iter(|| black_box(infotaxis.choose(black_box(&belief)).unwrap()))
    });
    let mut scratch = vec![T::ZERO; case.grid().cells()];
    let mut sai = SpaceAwareInfotaxis::new(lik, &mut scratch).unwrap();
    c.bench_function(&id("space_aware_decision"), |b| {
        b.iter(|| black_box(sai.choose(black_box(&belief)).unwrap()))
    });

    let mut scratch = vec![T::ZERO; 2 * case.grid().cells()];
    let (successor, own) = scratch.split_at_mut(case.grid().cells());
    let one_step = OneStep::Infotaxis(Infotaxis::new(lik, own).unwrap());
    let mut two_step = TwoStep::new(one_step, lik, successor).unwrap();
    c.bench_function(&id("two_step_infotaxis_decision"), |b| {
        b.iter(|| black_box(two_step.choose(black_box(&belief)).unwrap()))
    });

    // Alternate between two neighbouring cells with no hit: the belief keeps a realistic
    // shape and the update never becomes impossible.
    let here = belief.agent();
    let there = case.grid().step_or_stay(here, Action::YMinus);
    let mut toggle = false;
    c.bench_function(&id("belief_update"), |b| {
        b.iter(|| {
            toggle = !toggle;
            black_box(
                belief
                    .observe(&lik, if toggle { there } else { here }, 0)
                    .unwrap(),
            )
        })
    });
}

fn runtime(c: &mut Criterion) {
    for preset in Preset::ALL {
        bench_preset::<f64>(c, preset);
        bench_preset::<f32>(c, preset);
    }
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(30).warm_up_time(std::time::Duration::from_millis(300)).measurement_time(std::time::Duration::from_secs(1));
    targets = runtime
}
criterion_main!(benches);
