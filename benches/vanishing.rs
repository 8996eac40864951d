//! Vanishing stage speed at 640x480 on the default scenario's initial view (the alcove):
//! OpenCV's plain LSD as the reference, each detector alone, the whole stage from scratch
//! (detection, re-measurement, families, labels, `R_bar`) and in tracking mode.
//! `cargo bench --bench vanishing`

use avs::bridge::lines::{detect_segments, LineDetector};
use avs::scenario::Scenario;
use avs::sim::render;
use avs::target::{detect, Params as TargetParams};
use avs::vanishing::{Estimator, Params, Reference};
use criterion::{criterion_group, criterion_main, BatchSize, Criterion};

fn bench_vanishing(c: &mut Criterion) {
    let mut group = c.benchmark_group("vanishing");
    let scenario = Scenario::load("default").expect("built-in");
    let world = scenario.world().expect("world");
    let camera = scenario.true_camera();
    let render_params = scenario.render_params();
    let model = scenario.target_model();
    let start = scenario.initial_desired_from_camera().inverse() * world.desired_from_world;
    let step = avs::geometry::Pose::from_rotation_vector(
        avs::geometry::Vec3::new(0.0, 0.0, 0.01),
        avs::geometry::Vec3::new(0.002, 0.0, 0.0),
    );
    let desired = render(&world, &camera, &world.desired_from_world, &render_params, 100);
    let frames: Vec<_> = (0..3)
        .map(|k| {
            let mut pose = start;
            for _ in 0..k {
                pose = step * pose;
            }
            render(&world, &camera, &pose, &render_params, k)
        })
        .collect();
    let points: Vec<_> = frames
        .iter()
        .map(|f| {
            detect(f, &model, &TargetParams::default(), None)
                .expect("target in view")
                .points
        })
        .collect();
    let p_star = detect(&desired, &model, &TargetParams::default(), None)
        .expect("target")
        .points;
    let params = Params::default();
    let reference = Reference::from_image(&desired, Some(p_star), &params).expect("reference");

    group.bench_function("lsd-plain", |b| {
        b.iter(|| detect_segments(&frames[0], LineDetector::Lsd, 0.0).expect("lsd"))
    });
    for (name, detector) in [
        ("fld", LineDetector::Fld),
        ("lsd", LineDetector::Lsd),
        ("edlines", LineDetector::EdLines),
    ] {
        group.bench_function(format!("detector/{name}"), |b| {
            b.iter(|| detect_segments(&frames[0], detector, params.min_segment_length).expect("detector"))
        });
    }
    let mut estimator = Estimator::new(reference, params);
    group.bench_function("scratch", |b| {
        b.iter(|| {
            estimator.reset();
            estimator.process(&frames[0], Some(&points[0]))
        })
    });
    estimator.reset();
    let r0 = estimator.process(&frames[0], Some(&points[0]));
    let r1 = estimator.process(&frames[1], Some(&points[1]));
    println!(
        "first frame: {:?}; second frame tracked {}: {:?}",
        r0.estimate.as_ref().map(|e| e.mode),
        r1.tracked,
        r1.estimate.as_ref().map(|e| e.mode)
    );
    group.bench_function("track", |b| {
        b.iter_batched(
            || estimator.clone(),
            |mut e| {
                let r = e.process(&frames[2], Some(&points[2]));
                assert!(r.tracked, "tracking mode");
                r
            },
            BatchSize::SmallInput,
        )
    });
    group.finish();
}

criterion_group!(benches, bench_vanishing);
criterion_main!(benches);
