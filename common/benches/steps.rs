//! Micro-benchmarks of the hot paths: one step of each control law, one plant step (RK4
//! with the input held), and the in-process simulation's ticks per second.
//! `cargo bench -p common --bench steps`.

use std::hint::black_box;

use common::config::ExperimentArgs;
use common::control::{ControlLaw, LawKind, Measurement};
use common::machine::Machine;
use common::model::V3;
use criterion::{criterion_group, criterion_main, Criterion, Throughput};

fn law_steps(c: &mut Criterion) {
    let mut g = c.benchmark_group("law step");
    for kind in [LawKind::MultiInput, LawKind::Robust, LawKind::SingleInput] {
        let exp =
            ExperimentArgs { controller: Some(kind), disturbance: Some(10.0), ..Default::default() }.resolve().unwrap();
        let mut law = exp.law();
        let x = Measurement { q: V3::new(0.1, 0.01, 0.05), dq: V3::new(0.3, -0.02, 0.2), ddq: V3::new(1.0, 0.1, -0.5) };
        let mut k = 0u64;
        g.bench_function(serde_json::to_value(kind).unwrap().as_str().unwrap(), |b| {
            b.iter(|| {
                k += 1;
                black_box(law.step(black_box(exp.time_of(k)), black_box(&x), 1e-3))
            })
        });
    }
    g.finish();
}

fn plant_step(c: &mut Criterion) {
    let exp = ExperimentArgs::default().resolve().unwrap();
    let mut m = Machine::new(exp.params(), exp.initial_state(), exp.period(), 1);
    let u = V3::new(100.0, 1.0, -50.0);
    c.bench_function("plant step (RK4, 1 substep)", |b| {
        b.iter(|| {
            m.step(black_box(&u), black_box(&V3::zeros()));
            black_box(m.measurement())
        })
    });
}

fn sim_ticks(c: &mut Criterion) {
    let mut g = c.benchmark_group("sim");
    let exp = ExperimentArgs { duration: Some(1.0), disturbance: Some(10.0), ..Default::default() }.resolve().unwrap();
    g.throughput(Throughput::Elements(exp.ticks()));
    g.bench_function("1000 ticks, robust, D = 10", |b| {
        b.iter(|| {
            common::sim::run(&exp, |r| {
                black_box(r);
            })
        })
    });
    g.finish();
}

criterion_group!(benches, law_steps, plant_step, sim_ticks);
criterion_main!(benches);
