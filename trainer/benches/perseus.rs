//! One Perseus stage in each backup order, from the same set on the same beliefs: the
//! Bellman-error order backs every belief up to rank them, a random order only the beliefs it
//! takes. Beliefs along infotaxis searches (ε 0.1) on `windy-21x11`; the set is that of the
//! 12th Bellman-error stage, so that it has the hundreds of vectors where ranking dominates.
//! Run: `cargo bench -p plume-trainer --bench perseus` (both cores, as a solve runs).

use criterion::{Criterion, criterion_group, criterion_main};
use plume_host::policy::PolicySpec;
use plume_runtime::case::NamedCase;
use plume_trainer::eval::Mode;
use plume_trainer::pbvi::RelativeModel;
use plume_trainer::pbvi::beliefs::{Collection, collect};
use plume_trainer::pbvi::perseus::{BackupOrder, ValueFunction, stage};

fn perseus_stage(c: &mut Criterion) {
    let case = NamedCase::Windy21x11.case();
    let model = RelativeModel::new(&case, 0.98, 5.0).unwrap();
    let beliefs = collect(
        &case,
        &Collection {
            beliefs: 8000,
            policy: PolicySpec::from_name("infotaxis").unwrap(),
            epsilon: 0.1,
            keep: 1.0,
            seed: 0,
            mode: Mode::Physical,
        },
    )
    .unwrap();
    let mut current = ValueFunction::lower_bound(&model, &beliefs);
    for _ in 0..12 {
        current = stage(&model, &current, &beliefs, BackupOrder::BellmanError, None).0;
    }
    let mut group = c.benchmark_group(format!(
        "perseus_stage/windy-21x11/{}-beliefs/{}-vectors",
        beliefs.len(),
        current.set.len()
    ));
    group.sample_size(10);
    group.bench_function("bellman-error", |b| {
        b.iter(|| stage(&model, &current, &beliefs, BackupOrder::BellmanError, None))
    });
    group.bench_function("random", |b| {
        b.iter(|| {
            stage(
                &model,
                &current,
                &beliefs,
                BackupOrder::Random { seed: 3 },
                None,
            )
        })
    });
    group.finish();
}

criterion_group!(benches, perseus_stage);
criterion_main!(benches);
