//! The whole per-frame chain (target, vanishing points, signals) in tracking mode, at
//! 640x480 and 1280x720, on the default scenario's initial view and a steady motion; the
//! frame that re-detects the line families (every `redetect_every` frames); and, for
//! scale, the time to read the frame's pixels once (a sum over every byte).
//! `cargo bench --bench pipeline`

// criterion's macros generate undocumented functions.
#![allow(missing_docs)]

mod common;

use avs_vision::pipeline::{Params, Pipeline};
use criterion::{black_box, criterion_group, criterion_main, BatchSize, Criterion};

fn bench_pipeline(c: &mut Criterion) {
    let mut group = c.benchmark_group("pipeline");
    for size in common::SIZES {
        // Detections in the frame, so that the re-detection frame's cost is measured (by
        // default it runs beside the control path, and that frame costs a tracked one).
        let mut params = Params::default();
        params.vanishing.detect_beside = 0;
        let redetect = params.vanishing.redetect_every;
        let scene = common::scene("default", size, redetect + 1);
        let label = &scene.label;
        let (mut pipeline, _) =
            Pipeline::teach(&scene.desired, &scene.scenario.target_prior(), None, params).expect("taught");
        // Frame 0 detects, frame 1 is tracked: frame 2 is a steady tracking frame.
        let mut tracking = None;
        for (k, frame) in scene.frames.iter().enumerate().take(redetect) {
            if k == 2 {
                tracking = Some(pipeline.clone());
            }
            let out = pipeline.process(frame);
            assert!(
                out.signals.status == avs_core::signals::Status::Valid,
                "frame {k}: {:?}",
                out.signals.status
            );
        }
        let tracking = tracking.expect("three frames");
        let check = tracking.clone().process(&scene.frames[2]);
        assert!(check.vanishing.as_ref().is_some_and(|v| v.tracked), "tracking mode");
        group.bench_function(format!("{label}/track"), |b| {
            b.iter_batched(
                || tracking.clone(),
                |mut p| p.process(&scene.frames[2]),
                BatchSize::SmallInput,
            )
        });
        // The frame after `redetect - 1` tracked ones detects the families again.
        let check = pipeline.clone().process(&scene.frames[redetect]);
        assert!(check.vanishing.as_ref().is_some_and(|v| !v.tracked), "re-detection");
        group.bench_function(format!("{label}/redetect"), |b| {
            b.iter_batched(
                || pipeline.clone(),
                |mut p| p.process(&scene.frames[redetect]),
                BatchSize::SmallInput,
            )
        });
        // A repeated frame: compared with the last one (equal), nothing else runs.
        let mut repeated = tracking.clone();
        repeated.process(&scene.frames[2]);
        let check = repeated.clone().process(&scene.frames[2]);
        assert_eq!(check.signals.status, avs_core::signals::Status::Duplicate);
        group.bench_function(format!("{label}/duplicate"), |b| {
            b.iter_batched(
                || repeated.clone(),
                |mut p| p.process(&scene.frames[2]),
                BatchSize::SmallInput,
            )
        });
        let frame = &scene.frames[2];
        group.bench_function(format!("{label}/read-pixels-once"), |b| {
            b.iter(|| black_box(frame.as_raw()).iter().map(|&p| p as u32).sum::<u32>())
        });
    }
    group.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(30);
    targets = bench_pipeline
}
criterion_main!(benches);
