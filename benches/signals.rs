//! Signals stage speed: `G_n`, `g33`, `alpha_i`, `e_v` from four points and `R_bar`
//! (the default scenario's initial view, oracle inputs: the stage's cost does not depend
//! on pixels). `cargo bench --bench signals`

use avs::scenario::Scenario;
use avs::signals::{compute, Params};
use avs::sim::oracle::Truth;
use avs::vanishing::RotationSurrogate;
use criterion::{criterion_group, criterion_main, Criterion};

fn bench_signals(c: &mut Criterion) {
    let scenario = Scenario::load("default").expect("built-in");
    let world = scenario.world().expect("world");
    let camera = scenario.true_camera();
    let camera_from_desired = scenario.initial_desired_from_camera().inverse();
    let truth = Truth::new(&camera, &world, &camera_from_desired);
    let rotation = RotationSurrogate::from_r_bar(truth.r_bar, 0.0);
    let params = Params::default();
    c.bench_function("signals/compute", |b| {
        b.iter(|| compute(&truth.desired_points, Some(&truth.points), Ok(&rotation), &params))
    });
    let more: Vec<_> = truth
        .points
        .iter()
        .chain(truth.points.iter().take(2))
        .copied()
        .collect();
    let more_star: Vec<_> = truth
        .desired_points
        .iter()
        .chain(truth.desired_points.iter().take(2))
        .copied()
        .collect();
    c.bench_function("signals/compute-6-points", |b| {
        b.iter(|| compute(&more_star, Some(&more), Ok(&rotation), &params))
    });
}

criterion_group!(benches, bench_signals);
criterion_main!(benches);
