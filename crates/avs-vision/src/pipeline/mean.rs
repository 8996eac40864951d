//! The mean of several frames of a still camera: what to teach from.
//!
//! The desired view is measured once and every later frame is compared with it, so the
//! noise of the one desired frame is not averaged out by the loop: it moves the goal. On
//! the pixel study's trial 11 (a 315 px camera, sensor noise of 2 gray levels) a single
//! desired frame biased `R_bar` at the goal by 0.26 degrees, the mean of 16 frames by 0.07
//! (`tests/stages/vanishing.rs`). A camera held at the goal gives such frames for free.

use image::GrayImage;

/// Why frames have no mean.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum MeanFrameError {
    /// No frame given.
    #[error("no frame to average")]
    NoFrame,
    /// The frames are not all one size.
    #[error("frame {index} is {found:?}, the first is {expected:?}")]
    SizeMismatch {
        /// The frame's position in the list.
        index: usize,
        /// Its size.
        found: (u32, u32),
        /// The first frame's size.
        expected: (u32, u32),
    },
}

/// The per-pixel mean of `frames`, rounded to the nearest gray level.
///
/// ```
/// use avs_vision::pipeline::mean_frame;
/// use image::{GrayImage, Luma};
///
/// let frames = [GrayImage::from_pixel(4, 3, Luma([10])), GrayImage::from_pixel(4, 3, Luma([13]))];
/// let mean = mean_frame(&frames)?;
/// assert!(mean.pixels().all(|p| p.0[0] == 12)); // 11.5 rounds up
/// # Ok::<(), avs_vision::pipeline::MeanFrameError>(())
/// ```
pub fn mean_frame(frames: &[GrayImage]) -> Result<GrayImage, MeanFrameError> {
    let first = frames.first().ok_or(MeanFrameError::NoFrame)?;
    let expected = first.dimensions();
    for (index, f) in frames.iter().enumerate() {
        if f.dimensions() != expected {
            return Err(MeanFrameError::SizeMismatch {
                index,
                found: f.dimensions(),
                expected,
            });
        }
    }
    let mut sums = vec![0u32; first.as_raw().len()];
    for f in frames {
        for (s, &p) in sums.iter_mut().zip(f.as_raw()) {
            *s += u32::from(p);
        }
    }
    let n = frames.len() as u32;
    // Round half up: (2 s + n) / (2 n).
    let raw = sums.iter().map(|&s| ((2 * s + n) / (2 * n)) as u8).collect();
    Ok(GrayImage::from_raw(expected.0, expected.1, raw).expect("sized from the first frame"))
}

#[cfg(test)]
mod tests {
    use super::*;
    use image::Luma;

    #[test]
    fn the_mean_of_noisy_frames_is_nearer_the_clean_one() {
        // A ramp with +-3 gray levels of noise, each sign in half the frames at every
        // pixel: the mean of the 16 is the ramp itself, where each frame is 3 off.
        let clean = GrayImage::from_fn(32, 8, |x, _| Luma([(x * 6) as u8 + 20]));
        let frames: Vec<GrayImage> = (0..16)
            .map(|k| {
                GrayImage::from_fn(32, 8, |x, y| {
                    let sign = if (x + y + k) % 2 == 0 { 3 } else { -3 };
                    Luma([(clean.get_pixel(x, y).0[0] as i32 + sign) as u8])
                })
            })
            .collect();
        let mean = mean_frame(&frames).unwrap();
        assert_eq!(mean, clean);
    }

    #[test]
    fn frames_of_two_sizes_or_none_have_no_mean() {
        assert_eq!(mean_frame(&[]), Err(MeanFrameError::NoFrame));
        let err = mean_frame(&[GrayImage::new(4, 3), GrayImage::new(3, 4)]).unwrap_err();
        assert_eq!(err.to_string(), "frame 1 is (3, 4), the first is (4, 3)");
    }
}
