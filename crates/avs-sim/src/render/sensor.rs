//! The sensor: vignetting, gain and offset, Gaussian PSF, noise, 8-bit quantization.

use super::RenderParams;
use crate::TrueCamera;
use image::GrayImage;
use rand::{RngCore, SeedableRng};
use rayon::prelude::*;
use statrs::distribution::{ContinuousCDF, Normal};
use std::sync::OnceLock;

/// Gray level of radiance `1` (8 bits).
const FULL_SCALE: f64 = 255.0;
/// Largest corner darkening vignetting may ask for (a fraction; `1` would divide by zero).
const MAX_VIGNETTING: f64 = 0.95;
/// Radius of the blur kernel, in sigmas.
const KERNEL_RADIUS_SIGMAS: f64 = 3.0;
/// Uniform bits per noise draw: each picks one of `2^16` normal quantiles
/// ([`normal_quantiles`]).
const NOISE_INDEX_BITS: u32 = 16;
/// Noise draws per 64-bit output of a row's generator.
const DRAWS_PER_WORD: usize = (u64::BITS / NOISE_INDEX_BITS) as usize;
/// Picks a draw's bits out of a generator's word.
const NOISE_INDEX_MASK: u64 = (1 << NOISE_INDEX_BITS) - 1;

/// Turn radiance (`[0, 1]` units, row-major) into an 8-bit image.
pub fn expose(radiance: &[f32], camera: &TrueCamera, params: &RenderParams, frame_index: u64) -> GrayImage {
    let (w, h) = (camera.width as usize, camera.height as usize);
    // The row-blurred image is kept for the next frame of this thread: a fresh 1.2 MB
    // buffer per frame (640x480) costs its page faults every time.
    let blur =
        (params.blur_sigma_px > 0.0).then(|| Blur::across_rows(radiance, w, params.blur_sigma_px, ACROSS_ROWS.take()));
    let response = Response::new(params, w, h);
    let mut out = vec![0u8; w * h];
    // Per thread, the row's blurred radiance, signal and noise deviation.
    let scratch = || (vec![0f32; w], vec![0f64; w], vec![0f64; w]);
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
            response.signal(r, radiance, values);
            if response.noisy {
                // One generator per row and frame: deterministic whatever the thread schedule.
                let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(
                    params.seed ^ frame_index.wrapping_mul(crate::hash::GOLDEN_GAMMA) ^ ((r as u64) << 40),
                );
                response.deviations(values, deviations);
                add_noise(values, deviations, &mut rng);
            }
            for (px, value) in row.iter_mut().zip(values.iter()) {
                *px = quantize(*value);
            }
        });
    if let Some(blur) = blur {
        ACROSS_ROWS.set(blur.across);
    }
    GrayImage::from_raw(w as u32, h as u32, out).expect("buffer has width * height bytes")
}

/// The sensor's response for one frame: radiance to signal (gray levels, before noise and
/// quantization), and the noise's deviation at each signal.
struct Response {
    gain: f64,
    offset: f64,
    /// Vignetting about the image centre: the signal is divided by `(1 + k r^2)^2`, with
    /// `r = 1` at the corners and `k` chosen so that the corners lose the fraction
    /// `vignetting` (`0`: none).
    k_vig: f64,
    /// The image centre, and `r^2` at the corners.
    centre: (f64, f64),
    r_max2: f64,
    /// Noise variance `sigma^2 + shot_noise signal`.
    variance_floor: f64,
    shot_noise: f64,
    noise_sigma: f64,
    noisy: bool,
}

impl Response {
    fn new(params: &RenderParams, w: usize, h: usize) -> Response {
        let k_vig = if params.vignetting > 0.0 {
            (1.0 / (1.0 - params.vignetting.min(MAX_VIGNETTING))).sqrt() - 1.0
        } else {
            0.0
        };
        let centre = ((w as f64 - 1.0) / 2.0, (h as f64 - 1.0) / 2.0);
        Response {
            gain: params.gain,
            offset: params.offset,
            k_vig,
            centre,
            r_max2: centre.0 * centre.0 + centre.1 * centre.1,
            variance_floor: params.noise_sigma * params.noise_sigma,
            shot_noise: params.shot_noise,
            noise_sigma: params.noise_sigma,
            noisy: params.noise_sigma > 0.0 || params.shot_noise > 0.0,
        }
    }

    /// Row `r`'s signal from its radiance, into `values` (loops without a branch, which
    /// the compiler runs two pixels at a time).
    fn signal(&self, r: usize, radiance: &[f32], values: &mut [f64]) {
        let (gain, offset, k) = (self.gain, self.offset, self.k_vig);
        if k == 0.0 {
            for (value, &l) in values.iter_mut().zip(radiance) {
                *value = l as f64 * FULL_SCALE * gain + offset;
            }
            return;
        }
        let dy2 = (r as f64 - self.centre.1).powi(2);
        for (c, (value, &l)) in values.iter_mut().zip(radiance).enumerate() {
            let r2 = ((c as f64 - self.centre.0).powi(2) + dy2) / self.r_max2;
            *value = l as f64 * FULL_SCALE / (1.0 + k * r2).powi(2) * gain + offset;
        }
    }

    /// The noise's deviation at each of a row's signal `values`, into `deviations`.
    fn deviations(&self, values: &[f64], deviations: &mut [f64]) {
        if self.shot_noise > 0.0 {
            for (sd, value) in deviations.iter_mut().zip(values) {
                *sd = (self.variance_floor + self.shot_noise * value.max(0.0)).sqrt();
            }
        } else {
            deviations.fill(self.noise_sigma);
        }
    }
}

/// Add `deviations[c] z_c` to `values[c]`, `z_c` standard normal draws from `rng`: each
/// word of the generator gives four draws, 16 bits each picking one of the quantiles of
/// [`normal_quantiles`] (a table look-up, where a ziggurat draw costs a word, a branch and
/// two look-ups per pixel; the sensor was 70% draws).
fn add_noise(values: &mut [f64], deviations: &[f64], rng: &mut impl RngCore) {
    let quantiles = normal_quantiles();
    for (values, deviations) in values.chunks_mut(DRAWS_PER_WORD).zip(deviations.chunks(DRAWS_PER_WORD)) {
        let mut bits = rng.next_u64();
        for (value, sd) in values.iter_mut().zip(deviations) {
            *value += sd * quantiles[(bits & NOISE_INDEX_MASK) as usize] as f64;
            bits >>= NOISE_INDEX_BITS;
        }
    }
}

/// The standard normal's quantiles at the middles of `2^16` bins of equal probability,
/// `z_i = Phi^-1((i + 1/2) / 2^16)`, scaled to unit variance (the midpoints alone give
/// 0.99998): a draw that picks one with 16 uniform bits is a standard normal draw
/// quantized into bins of probability `2^-16` (steps of 0.00004 sigma at the centre), with
/// mean 0, variance 1, and tails cut at 4.32 sigma, which a normal passes once in 65,000
/// draws (five pixels of a 640x480 frame).
fn normal_quantiles() -> &'static [f32] {
    static QUANTILES: OnceLock<Vec<f32>> = OnceLock::new();
    QUANTILES.get_or_init(|| {
        let n = 1usize << NOISE_INDEX_BITS;
        let normal = Normal::new(0.0, 1.0).expect("the standard normal is a distribution");
        let z: Vec<f64> = (0..n)
            .map(|i| normal.inverse_cdf((i as f64 + 0.5) / n as f64))
            .collect();
        let scale = (z.iter().map(|z| z * z).sum::<f64>() / n as f64).sqrt().recip();
        z.iter().map(|z| (z * scale) as f32).collect()
    })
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

#[cfg(test)]
mod tests {
    use super::*;

    /// The sensor's draws, as it makes them (four per word of a row's generator): a million
    /// of them against the standard normal's moments, its probabilities within 1, 2 and 3
    /// sigma, and the independence of neighbouring draws, which share a word.
    #[test]
    fn noise_draws_are_standard_normal_and_independent() {
        const N: usize = 1 << 20;
        let mut z = vec![0.0; N];
        let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(7);
        add_noise(&mut z, &vec![1.0; N], &mut rng);
        let n = N as f64;
        let mean = z.iter().sum::<f64>() / n;
        let moment = |k: i32| z.iter().map(|z| (z - mean).powi(k)).sum::<f64>() / n;
        let (var, kurtosis) = (moment(2), moment(4) / moment(2).powi(2));
        // Sampling deviations over 2^20 draws: mean 0.001, variance 0.0014, kurtosis 0.0048;
        // the bounds are about 4 of them.
        assert!(mean.abs() < 0.004, "mean {mean}");
        assert!((var - 1.0).abs() < 0.006, "variance {var}");
        assert!((kurtosis - 3.0).abs() < 0.02, "kurtosis {kurtosis}");
        for (k, p) in [(1.0, 0.682_689_5), (2.0, 0.954_499_7), (3.0, 0.997_300_2)] {
            let inside = z.iter().filter(|z| z.abs() < k).count() as f64 / n;
            let sd = (p * (1.0 - p) / n).sqrt();
            assert!((inside - p).abs() < 4.0 * sd, "within {k} sigma: {inside} vs {p}");
        }
        // Correlation of draws `lag` apart (1 to 3 share a word, 4 is the next word):
        // sampling deviation 0.001.
        for lag in 1..=8 {
            let r = z
                .iter()
                .zip(&z[lag..])
                .map(|(a, b)| (a - mean) * (b - mean))
                .sum::<f64>()
                / (n * var);
            assert!(r.abs() < 0.004, "lag {lag}: correlation {r}");
        }
    }

    #[test]
    fn normal_quantiles_are_the_normal_s_at_unit_variance() {
        let q = normal_quantiles();
        let n = q.len();
        assert_eq!(n, 1 << 16);
        assert!(q.windows(2).all(|w| w[0] < w[1]), "increasing");
        assert!((0..n / 2).all(|i| q[i] == -q[n - 1 - i]), "symmetric");
        let var = q.iter().map(|&z| z as f64 * z as f64).sum::<f64>() / n as f64;
        assert!((var - 1.0).abs() < 1e-6, "variance {var}");
        // The 97.5% point of the standard normal is 1.959964 (bin 63897 holds p = 0.975).
        let i = (0.975 * n as f64) as usize;
        assert!((q[i] - 1.959_964).abs() < 2e-4, "97.5% quantile {}", q[i]);
        // The tails stop at the last bin's middle: Phi^-1(1 - 2^-17) = 4.3249 (times 1.00001).
        assert!((q[n - 1] - 4.325).abs() < 0.002, "largest draw {}", q[n - 1]);
    }
}
