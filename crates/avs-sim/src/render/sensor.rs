//! The sensor: vignetting, gain and offset, Gaussian PSF, noise, 8-bit quantization.

use super::RenderParams;
use crate::TrueCamera;
use image::GrayImage;
use rand::SeedableRng;
use rand_distr::{Distribution, StandardNormal};
use rayon::prelude::*;

/// Gray level of radiance `1` (8 bits).
const FULL_SCALE: f64 = 255.0;
/// Largest corner darkening vignetting may ask for (a fraction; `1` would divide by zero).
const MAX_VIGNETTING: f64 = 0.95;
/// Radius of the blur kernel, in sigmas.
const KERNEL_RADIUS_SIGMAS: f64 = 3.0;

/// Turn radiance (`[0, 1]` units, row-major) into an 8-bit image.
pub fn expose(radiance: &[f32], camera: &TrueCamera, params: &RenderParams, frame_index: u64) -> GrayImage {
    let (w, h) = (camera.width as usize, camera.height as usize);
    // The row-blurred image is kept for the next frame of this thread: a fresh 1.2 MB
    // buffer per frame (640x480) costs its page faults every time.
    let blur =
        (params.blur_sigma_px > 0.0).then(|| Blur::across_rows(radiance, w, params.blur_sigma_px, ACROSS_ROWS.take()));
    // Vignetting about the image centre: 1 / (1 + k r^2)^2 with r = 1 at the corners,
    // k chosen so the corners lose the fraction `vignetting`.
    let k_vig = if params.vignetting > 0.0 {
        (1.0 / (1.0 - params.vignetting.min(MAX_VIGNETTING))).sqrt() - 1.0
    } else {
        0.0
    };
    let (cx, cy) = ((w as f64 - 1.0) / 2.0, (h as f64 - 1.0) / 2.0);
    let r_max2 = cx * cx + cy * cy;
    let noisy = params.noise_sigma > 0.0 || params.shot_noise > 0.0;
    let variance_floor = params.noise_sigma * params.noise_sigma;
    let mut out = vec![0u8; w * h];
    // Per thread, the row's blurred radiance, signal and noise deviation.
    let scratch = || (vec![0f32; w], vec![0.0; w], vec![0.0; w]);
    out.par_chunks_mut(w)
        .enumerate()
        .for_each_init(scratch, |(blurred, values, deviations), (r, row)| {
            let radiance = match &blur {
                Some(blur) => {
                    blur.down_columns(r, h, blurred);
                    &blurred[..]
                }
                None => &radiance[r * w..(r + 1) * w],
            };
            // One generator per row and frame: deterministic whatever the thread schedule.
            let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(
                params.seed ^ frame_index.wrapping_mul(crate::hash::GOLDEN_GAMMA) ^ ((r as u64) << 40),
            );
            let dy2 = (r as f64 - cy).powi(2);
            // The signal and its noise's deviation for the whole row first (no dependence
            // between pixels, so the divisions and roots overlap), then the noise draws, which
            // follow one generator.
            for (c, value) in values.iter_mut().enumerate() {
                *value = radiance[c] as f64 * FULL_SCALE;
                if k_vig > 0.0 {
                    let r2 = ((c as f64 - cx).powi(2) + dy2) / r_max2;
                    *value /= (1.0 + k_vig * r2).powi(2);
                }
                *value = *value * params.gain + params.offset;
            }
            if params.shot_noise > 0.0 {
                for (sd, value) in deviations.iter_mut().zip(values.iter()) {
                    *sd = (variance_floor + params.shot_noise * value.max(0.0)).sqrt();
                }
            } else {
                deviations.fill(params.noise_sigma);
            }
            for ((px, value), sd) in row.iter_mut().zip(values.iter()).zip(deviations.iter()) {
                let mut value = *value;
                if noisy {
                    let z: f64 = StandardNormal.sample(&mut rng);
                    value += sd * z;
                }
                *px = quantize(value);
            }
        });
    if let Some(blur) = blur {
        ACROSS_ROWS.set(blur.across);
    }
    GrayImage::from_raw(w as u32, h as u32, out).expect("buffer has width * height bytes")
}

thread_local! {
    /// The last frame's row-blurred image on this thread ([`Blur::across`]), for reuse.
    static ACROSS_ROWS: std::cell::Cell<Vec<f32>> = const { std::cell::Cell::new(Vec::new()) };
}

/// The 8-bit level of `value`: clamped to `[0, 255]`, rounded half up (`floor(v + 0.5)`,
/// no libm call: the baseline x86-64 target has no rounding instruction).
#[inline]
fn quantize(value: f64) -> u8 {
    // `as u8` truncates, which is the floor of a non-negative value; NaN gives 0.
    (value.clamp(0.0, FULL_SCALE) + 0.5) as u8
}

/// A separable Gaussian blur, kernel radius `ceil(3 sigma)`, edges clamped: the pass along
/// the rows over the whole image, the pass down the columns one output row at a time (so
/// the sensor blurs each row where it uses it, and no second image is made).
struct Blur {
    kernel: Vec<f32>,
    radius: usize,
    /// The image blurred along its rows.
    across: Vec<f32>,
    w: usize,
}

impl Blur {
    /// The kernel for `sigma`, and `img` (`w` wide) blurred along its rows into `across`
    /// (any length: every element is written).
    fn across_rows(img: &[f32], w: usize, sigma: f64, mut across: Vec<f32>) -> Blur {
        let radius = (KERNEL_RADIUS_SIGMAS * sigma).ceil() as usize;
        let mut kernel: Vec<f32> = (0..=2 * radius)
            .map(|i| {
                let d = i as f64 - radius as f64;
                (-(d * d) / (2.0 * sigma * sigma)).exp() as f32
            })
            .collect();
        let sum: f32 = kernel.iter().sum();
        kernel.iter_mut().for_each(|k| *k /= sum);
        across.resize(img.len(), 0.0);
        across.par_chunks_mut(w).enumerate().for_each(|(r, out)| {
            blur_row(&img[r * w..(r + 1) * w], &kernel, radius, out);
        });
        Blur {
            kernel,
            radius,
            across,
            w,
        }
    }

    /// Output row `r` of an image `h` high: the rows blurred across, summed down the
    /// columns tap by tap (a loop the compiler vectorizes).
    fn down_columns(&self, r: usize, h: usize, out: &mut [f32]) {
        let w = self.w;
        out.fill(0.0);
        for (k, &kv) in self.kernel.iter().enumerate() {
            let src = (r + k).saturating_sub(self.radius).min(h - 1);
            for (o, &x) in out.iter_mut().zip(&self.across[src * w..(src + 1) * w]) {
                *o += kv * x;
            }
        }
    }
}

/// One row of the horizontal pass: `out[c] = sum_k kernel[k] src[clamp(c + k - radius)]`,
/// tap by tap over the interior (a loop the compiler vectorizes), the clamped ends apart.
fn blur_row(src: &[f32], kernel: &[f32], radius: usize, out: &mut [f32]) {
    let w = src.len();
    let at = |c: usize| -> f32 {
        kernel
            .iter()
            .enumerate()
            .map(|(k, kv)| kv * src[(c + k).saturating_sub(radius).min(w - 1)])
            .sum()
    };
    if w <= 2 * radius {
        for (c, o) in out.iter_mut().enumerate() {
            *o = at(c);
        }
        return;
    }
    let interior = radius..w - radius;
    out[interior.clone()].iter_mut().for_each(|o| *o = 0.0);
    for (k, &kv) in kernel.iter().enumerate() {
        let shifted = &src[k..k + interior.len()];
        for (o, &x) in out[interior.clone()].iter_mut().zip(shifted) {
            *o += kv * x;
        }
    }
    for c in (0..radius).chain(w - radius..w) {
        out[c] = at(c);
    }
}
