//! The synthetic renderer: a camera pose and the true `A` in, 8-bit gray pixels out.
//!
//! 1. **Geometry** ([`raster`]): one ray per sample, `d = R_world_from_camera A^-1 [u, v, 1]`,
//!    against every textured rectangle of the world whose conservative image bounding box
//!    (after clipping to the near plane) holds the sample; the nearest hit in front of the
//!    camera wins, no hit is sky. Nothing is projected, so geometry behind the camera or
//!    across the near plane cannot make artefacts.
//! 2. **Anti-aliasing**: albedo is sampled at every pixel corner; a pixel whose four
//!    corners agree is uniform, any other gets `n^2` samples (`n = ceil(sqrt(samples_per_pixel))`)
//!    in an n-rooks pattern jittered by a hash of the pixel, i.e. an unbiased box filter over
//!    the pixel's area whose error is noise (a regular grid would snap near-vertical and
//!    near-horizontal edges to `1/n` px, which straight-line measurements notice).
//!    Textures are piecewise constant, so this is exact away from features thinner than a
//!    pixel; they are kept at least a few millimetres wide. The corners of an 8x8 block
//!    proven to show one surface and one albedo (four corner rays, nothing nearer in its
//!    frustum, no edge of texture, target or distractor in its footprint) are filled
//!    without their rays: the image is bit for bit the one of a ray per corner. With
//!    [`AntiAliasing::ExactArea`], a block that sees one surface gets each pixel's mean
//!    albedo from the exact areas of its texture's pieces instead (`coverage`).
//! 3. **Light and sensor** ([`sensor`]): smooth illumination over the world (uneven light),
//!    gain and offset, vignetting, Gaussian PSF, Gaussian plus signal-dependent noise
//!    (a normal quantized to 2^16 levels, drawn by table look-up), rounding to 8 bits. Deterministic for a seed and a frame index.

mod coverage;
mod light;
pub mod raster;
pub mod sensor;

use super::{TrueCamera, World};
use avs_core::geometry::Pose;
use image::GrayImage;

/// How to render. Lighting values are relative: `1.0` gain, `0.0` offset is neutral.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RenderParams {
    /// Anti-aliasing samples for pixels on an edge (`1` = no anti-aliasing).
    pub samples_per_pixel: u32,
    /// Standard deviation of additive Gaussian noise, gray levels.
    pub noise_sigma: f64,
    /// Signal-dependent (shot) noise: variance per gray level of signal.
    pub shot_noise: f64,
    /// Gaussian PSF standard deviation, pixels (`0` = none).
    pub blur_sigma_px: f64,
    /// Multiplicative gain.
    pub gain: f64,
    /// Additive offset, gray levels.
    pub offset: f64,
    /// Vignetting strength `0..=1`: relative darkening at the image corners is about this.
    pub vignetting: f64,
    /// Amplitude `0..=1` of a smooth illumination field over the world.
    pub uneven_light: f64,
    /// Seed of noise and light field.
    pub seed: u64,
    /// How edge pixels of a block that sees one surface are anti-aliased.
    pub anti_aliasing: AntiAliasing,
}

/// How the renderer anti-aliases the pixels of a block that sees one surface with edges of
/// its texture on it (pixels where several surfaces meet always get samples).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Deserialize, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum AntiAliasing {
    /// The n-rooks samples of each pixel whose corners disagree (`samples_per_pixel`).
    #[default]
    Samples,
    /// Each pixel's mean albedo from the exact areas its texture's pieces cover in it
    /// (ellipses flattened within 0.005 px): no sampling noise on those edges, and
    /// faster (`BENCHMARKS.md`).
    ExactArea,
}

impl Default for RenderParams {
    fn default() -> Self {
        Self {
            samples_per_pixel: 16,
            noise_sigma: 0.0,
            shot_noise: 0.0,
            blur_sigma_px: 0.0,
            gain: 1.0,
            offset: 0.0,
            vignetting: 0.0,
            uneven_light: 0.0,
            seed: 0,
            anti_aliasing: AntiAliasing::Samples,
        }
    }
}

/// Render one frame exposed while the camera moves through `camera_from_world_path`
/// (motion blur): the radiance is averaged over the poses, then the sensor acts once.
pub fn render_motion_blurred(
    world: &World,
    camera: &TrueCamera,
    camera_from_world_path: &[Pose],
    params: &RenderParams,
    frame_index: u64,
) -> GrayImage {
    let mut sum = vec![0f32; camera.width as usize * camera.height as usize];
    for pose in camera_from_world_path {
        for (s, r) in sum.iter_mut().zip(raster::radiance(world, camera, pose, params)) {
            *s += r;
        }
    }
    let n = camera_from_world_path.len().max(1) as f32;
    sum.iter_mut().for_each(|s| *s /= n);
    sensor::expose(&sum, camera, params, frame_index)
}

/// Render one frame (`frame_index` selects the noise realization).
///
/// ```
/// use avs_sim::{render, scenario::Scenario, RenderParams, TrueCamera};
///
/// let world = Scenario::load("default")?.world()?;
/// // A small camera at the desired pose: the target's dots are dark on a light plate.
/// let camera = TrueCamera::new(160, 120, [200.0, 0.0, 200.0, 80.0, 60.0]);
/// let pose = world.desired_from_world;
/// let image = render(&world, &camera, &pose, &RenderParams::default(), 0);
/// assert_eq!(image.dimensions(), (160, 120));
/// let o1 = camera.project(&pose.transform_point(&world.target_points_in_world[0])).unwrap();
/// assert!(image.get_pixel(o1.u.round() as u32, o1.v.round() as u32)[0] < 100);
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
pub fn render(
    world: &World,
    camera: &TrueCamera,
    camera_from_world: &Pose,
    params: &RenderParams,
    frame_index: u64,
) -> GrayImage {
    let radiance = raster::radiance(world, camera, camera_from_world, params);
    sensor::expose(&radiance, camera, params, frame_index)
}

/// Renders one camera's frames in a world, tracing the scene again only when the pose or
/// the parameters change: a camera that holds still (a loop that commands no motion)
/// costs only the sensor, and every frame is the one [`render`] gives for its index.
///
/// ```
/// use avs_sim::{render, render::RadianceCache, scenario::Scenario, RenderParams, TrueCamera};
///
/// let world = Scenario::load("default")?.world()?;
/// let camera = TrueCamera::new(160, 120, [200.0, 0.0, 200.0, 80.0, 60.0]);
/// let params = RenderParams { noise_sigma: 2.0, ..RenderParams::default() };
/// let pose = world.desired_from_world;
/// let mut cache = RadianceCache::default();
/// let first = cache.render(&world, &camera, &pose, &params, 3);
/// let again = cache.render(&world, &camera, &pose, &params, 4);
/// assert_eq!(first, render(&world, &camera, &pose, &params, 3));
/// assert_eq!(again, render(&world, &camera, &pose, &params, 4));
/// assert_eq!(cache.traced(), 1, "the second frame reused the radiance");
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
#[derive(Debug, Default)]
pub struct RadianceCache {
    /// The last pose and parameters traced, and their radiance.
    last: Option<(Pose, RenderParams, Vec<f32>)>,
    /// How many frames were traced.
    traced: usize,
}

impl RadianceCache {
    /// The frame [`render`] gives, for the world and camera this cache is used with.
    pub fn render(
        &mut self,
        world: &World,
        camera: &TrueCamera,
        camera_from_world: &Pose,
        params: &RenderParams,
        frame_index: u64,
    ) -> GrayImage {
        let radiance = match &mut self.last {
            Some((pose, p, radiance)) if pose == camera_from_world && p == params => radiance,
            last => {
                self.traced += 1;
                // The last frame's buffer, overwritten.
                let mut radiance = last.take().map(|(_, _, buffer)| buffer).unwrap_or_default();
                raster::radiance_into(world, camera, camera_from_world, params, &mut radiance);
                &last.insert((*camera_from_world, *params, radiance)).2
            }
        };
        sensor::expose(radiance, camera, params, frame_index)
    }

    /// Forget the last radiance (the world or the camera changed).
    pub fn clear(&mut self) {
        self.last = None;
    }

    /// How many frames were traced (the others reused the radiance).
    pub fn traced(&self) -> usize {
        self.traced
    }
}

/// Render frames of a still camera, one per noise realization in `frame_indices`: the
/// scene is traced once and only the sensor acts per frame (each frame is the one
/// [`render`] gives for its index).
///
/// ```
/// use avs_sim::{render, render_still, scenario::Scenario, RenderParams, TrueCamera};
///
/// let world = Scenario::load("default")?.world()?;
/// let camera = TrueCamera::new(160, 120, [200.0, 0.0, 200.0, 80.0, 60.0]);
/// let params = RenderParams { noise_sigma: 2.0, ..RenderParams::default() };
/// let pose = world.desired_from_world;
/// let frames = render_still(&world, &camera, &pose, &params, &[3, 4]);
/// assert_eq!(frames[0], render(&world, &camera, &pose, &params, 3));
/// assert_eq!(frames[1], render(&world, &camera, &pose, &params, 4));
/// assert_ne!(frames[0], frames[1], "two noise realizations");
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
pub fn render_still(
    world: &World,
    camera: &TrueCamera,
    camera_from_world: &Pose,
    params: &RenderParams,
    frame_indices: &[u64],
) -> Vec<GrayImage> {
    let radiance = raster::radiance(world, camera, camera_from_world, params);
    frame_indices
        .iter()
        .map(|&k| sensor::expose(&radiance, camera, params, k))
        .collect()
}
