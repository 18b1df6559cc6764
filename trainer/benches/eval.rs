//! `plume eval` throughput per preset: infotaxis episodes per second (marginal mode, f64, one
//! thread, so that figures compare across machines with different core counts).
//! Run: `cargo bench -p plume-trainer --bench eval`.

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use plume_host::policy::PolicySpec;
use plume_runtime::case::Preset;
use plume_trainer::eval::{EvalConfig, Mode, Precision, evaluate};

fn eval(c: &mut Criterion) {
    let mut group = c.benchmark_group("eval_infotaxis_1thread");
    group.sample_size(10);
    for preset in Preset::ALL {
        let episodes = match preset {
            Preset::IsotropicSmall => 200,
            Preset::IsotropicLarge => 8,
            Preset::WindyDetections | Preset::WindyRare => 4,
        };
        let config = EvalConfig {
            case: preset.into(),
            policy: PolicySpec::from_name("infotaxis").unwrap(),
            compare: None,
            episodes,
            seed: 1,
            mode: Mode::Marginal,
            precision: Precision::F64,
            threads: Some(1),
            progress: false,
        };
        group.throughput(Throughput::Elements(episodes));
        group.bench_function(preset.name(), |b| b.iter(|| evaluate(&config).unwrap()));
    }
    group.finish();
}

criterion_group!(benches, eval);
criterion_main!(benches);
