//! Target stage speed at 640x480 on the built-in scenarios' initial views:
//! detection from scratch (disks, marker) and tracking the four points frame to frame.
//! `cargo bench --bench target`

use avs::scenario::Scenario;
use avs::sim::render;
use avs::target::{detect, Params, Tracker};
use criterion::{criterion_group, criterion_main, BatchSize, Criterion};

fn bench_target(c: &mut Criterion) {
    let mut group = c.benchmark_group("target");
    for name in ["default", "marker"] {
        let scenario = Scenario::load(name).expect("built-in");
        let world = scenario.world().expect("world");
        let camera = scenario.true_camera();
        let params = scenario.render_params();
        let model = scenario.target_model();
        let start = scenario.initial_desired_from_camera().inverse() * world.desired_from_world;
        // Three frames of a steady motion (0.6 degrees and 2 mm per frame): the tracker
        // sees the first two, the third is timed (the steady state of tracking).
        let step = avs::geometry::Pose::from_rotation_vector(
            avs::geometry::Vec3::new(0.0, 0.0, 0.01),
            avs::geometry::Vec3::new(0.002, 0.0, 0.0),
        );
        let frame0 = render(&world, &camera, &start, &params, 0);
        let pose1 = step * start;
        let frame1 = render(&world, &camera, &pose1, &params, 1);
        let frame2 = render(&world, &camera, &(step * pose1), &params, 2);
        detect(&frame0, &model, &Params::default(), None).expect("the target is in view");
        group.bench_function(format!("detect/{name}"), |b| {
            b.iter(|| detect(&frame0, &model, &Params::default(), None).expect("found"))
        });
        let mut first = Tracker::new(model, Params::default(), None);
        first.process(&frame0).expect("detected");
        // The first tracked frame: no velocity yet, the prediction is the last position.
        group.bench_function(format!("track-first/{name}"), |b| {
            b.iter_batched(
                || first.clone(),
                |mut tracker| tracker.process(&frame1).expect("tracked"),
                BatchSize::SmallInput,
            )
        });
        let mut primed = Tracker::new(model, Params::default(), None);
        primed.process(&frame0).expect("detected");
        primed.process(&frame1).expect("tracked");
        group.bench_function(format!("track/{name}"), |b| {
            b.iter_batched(
                || primed.clone(),
                |mut tracker| tracker.process(&frame2).expect("tracked"),
                BatchSize::SmallInput,
            )
        });
    }
    group.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(30);
    targets = bench_target
}
criterion_main!(benches);
