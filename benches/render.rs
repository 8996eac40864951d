//! Renderer speed: frames per second with anti-aliasing at 640x480 and 1280x720.
//! `cargo bench --bench render`

// criterion's macros generate undocumented functions.
#![allow(missing_docs)]

mod common;

use avs_sim::render;
use avs_sim::scenario::Scenario;
use criterion::{criterion_group, criterion_main, Criterion};

fn bench_render(c: &mut Criterion) {
    let scenario = Scenario::load("default").expect("built-in");
    let world = scenario.world().expect("world");
    // 16 samples on every edge pixel, whatever the default (exact areas are measured below).
    let params = avs_sim::RenderParams {
        anti_aliasing: avs_sim::AntiAliasing::Samples,
        ..scenario.render_params()
    };
    let start = scenario.initial_desired_from_camera().inverse() * world.desired_from_world;
    let mut group = c.benchmark_group("render");
    for (w, h) in common::SIZES {
        let camera = common::scaled_camera(&scenario, (w, h));
        for (name, pose) in [("desired", world.desired_from_world), ("initial", start)] {
            group.bench_function(format!("{w}x{h}/{name}/spp{}", params.samples_per_pixel), |b| {
                b.iter(|| render(&world, &camera, &pose, &params, 0))
            });
        }
    }
    // A study's frame: uneven light and vignetting (the study draws them per trial).
    let camera = scenario.true_camera();
    let study_light = avs_sim::RenderParams {
        uneven_light: 0.2,
        vignetting: 0.15,
        ..params
    };
    group.bench_function("640x480/initial/uneven-light", |b| {
        b.iter(|| render(&world, &camera, &start, &study_light, 0))
    });
    // The same frames with exact-area anti-aliasing (`[render] anti_aliasing`).
    let exact = |p: &avs_sim::RenderParams| avs_sim::RenderParams {
        anti_aliasing: avs_sim::AntiAliasing::ExactArea,
        ..*p
    };
    for (w, h) in common::SIZES {
        let camera = common::scaled_camera(&scenario, (w, h));
        let params = exact(&params);
        group.bench_function(format!("{w}x{h}/initial/exact-area"), |b| {
            b.iter(|| render(&world, &camera, &start, &params, 0))
        });
    }
    let study_exact = exact(&study_light);
    group.bench_function("640x480/initial/uneven-light/exact-area", |b| {
        b.iter(|| render(&world, &camera, &start, &study_exact, 0))
    });
    group.finish();
    // Stage split at 640x480, initial pose.
    let camera = scenario.true_camera();
    let mut stages = c.benchmark_group("render-stages");
    stages.bench_function("radiance/spp16", |b| {
        b.iter(|| avs_sim::render::raster::radiance(&world, &camera, &start, &params))
    });
    let no_aa = avs_sim::RenderParams {
        samples_per_pixel: 1,
        ..params
    };
    stages.bench_function("radiance/spp1", |b| {
        b.iter(|| avs_sim::render::raster::radiance(&world, &camera, &start, &no_aa))
    });
    let radiance = avs_sim::render::raster::radiance(&world, &camera, &start, &params);
    stages.bench_function("sensor/blur+noise", |b| {
        b.iter(|| avs_sim::render::sensor::expose(&radiance, &camera, &params, 0))
    });
    // A study's sensor: the middle of the ranges it draws from (src/study/draw.rs).
    let study_sensor = avs_sim::RenderParams {
        noise_sigma: 1.75,
        blur_sigma_px: 0.65,
        gain: 0.9,
        vignetting: 0.15,
        ..params
    };
    stages.bench_function("sensor/study-like", |b| {
        b.iter(|| avs_sim::render::sensor::expose(&radiance, &camera, &study_sensor, 0))
    });
    stages.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(20);
    targets = bench_render
}
criterion_main!(benches);
