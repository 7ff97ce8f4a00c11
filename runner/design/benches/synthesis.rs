//! A design of the reference's size: the preset vehicle with the reference weights
//! (plant order 6 with a (4,4) Padé, controller order 10), γ-iteration to 1e-4.
#![allow(clippy::unwrap_used)]

use criterion::{Criterion, criterion_group, criterion_main};

const WEIGHTS: &str = include_str!("../../../scenarios/design/reference-weights.toml");

fn bench(c: &mut Criterion) {
    let v = model::vehicle::Vehicle::load("tunnel-scale-2015").unwrap();
    let w = design::Weights::from_toml(WEIGHTS, "reference-weights.toml").unwrap();
    c.bench_function("synthesis_reference_size", |b| b.iter(|| design::synthesize(&v, &w).unwrap()));
}

criterion_group!(benches, bench);
criterion_main!(benches);
