//! Drawing an [`Overlay`] on a frame with OpenCV (`imgproc` primitives), and writing
//! frames to a video file (`videoio`).

use super::{CvContext, CvError};
use crate::geometry::PixelPoint;
use crate::overlay::{Overlay, Rgb, FAMILY_COLORS};
use image::GrayImage;
use opencv::core::{Mat, Point, Scalar, Size};
use opencv::prelude::*;
use opencv::{imgproc, videoio};

fn bgr(c: Rgb) -> Scalar {
    Scalar::new(c.2 as f64, c.1 as f64, c.0 as f64, 0.0)
}

fn pt(p: &PixelPoint) -> Point {
    // Sub-pixel positions with 4 fractional bits (OpenCV's `shift`).
    Point::new((p.u * 16.0).round() as i32, (p.v * 16.0).round() as i32)
}

/// The gray frame as a BGR image with the overlay drawn on it.
pub fn annotate(frame: &GrayImage, overlay: &Overlay) -> Result<Mat, CvError> {
    let gray = super::blobs::borrow_mat(frame)?;
    let mut img = Mat::default();
    imgproc::cvt_color_def(&gray, &mut img, imgproc::COLOR_GRAY2BGR).cv("gray to BGR")?;
    let (w, h) = (frame.width() as f64, frame.height() as f64);
    let line = |img: &mut Mat, a: &PixelPoint, b: &PixelPoint, c: Scalar, t: i32| {
        imgproc::line(img, pt(a), pt(b), c, t, imgproc::LINE_AA, 4).cv("draw line")
    };
    for (a, b, family) in &overlay.segments {
        line(&mut img, a, b, bgr(FAMILY_COLORS[family % FAMILY_COLORS.len()]), 1)?;
    }
    for (v, family) in &overlay.vanishing_points {
        let color = bgr(FAMILY_COLORS[family % FAMILY_COLORS.len()]);
        match v.to_pixel().filter(|p| p.u >= 0.0 && p.v >= 0.0 && p.u < w && p.v < h) {
            Some(p) => {
                imgproc::circle(&mut img, pt(&p), 6 * 16, color, 2, imgproc::LINE_AA, 4).cv("draw vanishing point")?
            }
            None => {
                // Outside the image (or at infinity): an arrow from the centre towards it.
                let d = v.vector();
                let c = PixelPoint::new(w / 2.0, h / 2.0);
                let (dx, dy) = if d[2].abs() > 1e-12 {
                    (d[0] / d[2] - c.u, d[1] / d[2] - c.v)
                } else {
                    (d[0], d[1])
                };
                let n = dx.hypot(dy).max(1e-12);
                let r = 0.45 * h;
                let tip = PixelPoint::new(c.u + dx / n * r, c.v + dy / n * r);
                let tail = PixelPoint::new(c.u + dx / n * (r - 30.0), c.v + dy / n * (r - 30.0));
                imgproc::arrowed_line(&mut img, pt(&tail), pt(&tip), color, 2, imgproc::LINE_AA, 4, 0.3)
                    .cv("draw vanishing direction")?;
            }
        }
    }
    let red = bgr((230, 40, 40));
    let green = bgr((40, 200, 60));
    for d in &overlay.desired {
        let s = 7.0;
        line(
            &mut img,
            &PixelPoint::new(d.u - s, d.v - s),
            &PixelPoint::new(d.u + s, d.v + s),
            red,
            2,
        )?;
        line(
            &mut img,
            &PixelPoint::new(d.u - s, d.v + s),
            &PixelPoint::new(d.u + s, d.v - s),
            red,
            2,
        )?;
    }
    // Clicked points: yellow crosses outlined in black (visible on dark and light dots).
    let yellow = bgr((250, 220, 0));
    for (k, c) in overlay.clicks.iter().enumerate() {
        let s = 10.0;
        for (color, thickness) in [(Scalar::all(0.0), 4), (yellow, 2)] {
            line(
                &mut img,
                &PixelPoint::new(c.u - s, c.v),
                &PixelPoint::new(c.u + s, c.v),
                color,
                thickness,
            )?;
            line(
                &mut img,
                &PixelPoint::new(c.u, c.v - s),
                &PixelPoint::new(c.u, c.v + s),
                color,
                thickness,
            )?;
            imgproc::put_text(
                &mut img,
                &format!("{}", k + 1),
                Point::new(c.u as i32 + 8, c.v as i32 + 22),
                imgproc::FONT_HERSHEY_SIMPLEX,
                0.6,
                color,
                thickness,
                imgproc::LINE_AA,
                false,
            )
            .cv("draw click")?;
        }
    }
    for (p, label, measured) in &overlay.points {
        let c = if *measured { green } else { red };
        imgproc::circle(&mut img, pt(p), 8 * 16, c, 2, imgproc::LINE_AA, 4).cv("draw point")?;
        imgproc::put_text(
            &mut img,
            label,
            Point::new(p.u as i32 + 10, p.v as i32 - 10),
            imgproc::FONT_HERSHEY_SIMPLEX,
            0.6,
            c,
            2,
            imgproc::LINE_AA,
            false,
        )
        .cv("draw label")?;
    }
    if let Some((p, q)) = &overlay.servo {
        line(&mut img, q, p, bgr((250, 200, 0)), 2)?;
    }
    if let Some((dx, dy)) = overlay.guidance {
        let c = PixelPoint::new(w / 2.0, h / 2.0);
        let tip = PixelPoint::new(c.u + dx, c.v + dy);
        imgproc::arrowed_line(
            &mut img,
            pt(&c),
            pt(&tip),
            bgr((255, 0, 255)),
            3,
            imgproc::LINE_AA,
            4,
            0.25,
        )
        .cv("draw guidance")?;
    }
    let frame_color = if overlay.valid { green } else { red };
    imgproc::rectangle_points(
        &mut img,
        Point::new(1, 1),
        Point::new(w as i32 - 2, h as i32 - 2),
        frame_color,
        2,
        imgproc::LINE_8,
        0,
    )
    .cv("draw border")?;
    for (k, text) in overlay.text.iter().enumerate() {
        let at = Point::new(8, 20 + 20 * k as i32);
        for (color, thickness) in [(Scalar::all(0.0), 3), (Scalar::all(255.0), 1)] {
            imgproc::put_text(
                &mut img,
                text,
                at,
                imgproc::FONT_HERSHEY_SIMPLEX,
                0.5,
                color,
                thickness,
                imgproc::LINE_AA,
                false,
            )
            .cv("draw text")?;
        }
    }
    Ok(img)
}

/// Write a BGR image to a PNG/JPEG file (by extension).
pub fn write_image(path: &std::path::Path, img: &Mat) -> Result<(), CvError> {
    let name = path.to_string_lossy().into_owned();
    let ok = opencv::imgcodecs::imwrite(&name, img, &opencv::core::Vector::new()).cv("write image")?;
    if ok {
        Ok(())
    } else {
        Err(CvError {
            context: "write image",
            source: opencv::Error::new(opencv::core::StsError, format!("cannot write {name}")),
        })
    }
}

/// A video file being written.
pub struct VideoSink {
    writer: videoio::VideoWriter,
}

impl VideoSink {
    /// Open `path` for `width x height` BGR frames at `fps` (codec by extension: MJPG for
    /// `.avi`, mp4v otherwise).
    pub fn create(path: &std::path::Path, width: u32, height: u32, fps: f64) -> Result<Self, CvError> {
        let name = path.to_string_lossy().into_owned();
        let is_avi = name.to_ascii_lowercase().ends_with(".avi");
        let fourcc = if is_avi {
            videoio::VideoWriter::fourcc('M', 'J', 'P', 'G')
        } else {
            videoio::VideoWriter::fourcc('m', 'p', '4', 'v')
        }
        .cv("video codec")?;
        let writer = videoio::VideoWriter::new(&name, fourcc, fps, Size::new(width as i32, height as i32), true)
            .cv("open video writer")?;
        if !writer.is_opened().cv("open video writer")? {
            return Err(CvError {
                context: "open video writer",
                source: opencv::Error::new(opencv::core::StsError, format!("cannot write {name}")),
            });
        }
        Ok(Self { writer })
    }

    /// Append a frame.
    pub fn write(&mut self, frame: &Mat) -> Result<(), CvError> {
        self.writer.write(frame).cv("write video frame")
    }

    /// Finish the file.
    pub fn finish(mut self) -> Result<(), CvError> {
        self.writer.release().cv("close video")
    }
}

/// Write a gray image with lines of black text from row `y0` (pixels), scaled by `scale`
/// (1 at 300 dpi), to a PNG.
pub fn write_gray_with_text(
    path: &std::path::Path,
    gray: &GrayImage,
    lines: &[&str],
    y0: i32,
    scale: f64,
) -> Result<(), CvError> {
    let borrowed = super::blobs::borrow_mat(gray)?;
    let mut img = borrowed.try_clone().cv("copy page")?;
    for (k, text) in lines.iter().enumerate() {
        imgproc::put_text(
            &mut img,
            text,
            Point::new((60.0 * scale) as i32, y0 + (k as f64 * 50.0 * scale) as i32),
            imgproc::FONT_HERSHEY_SIMPLEX,
            1.0 * scale,
            Scalar::all(0.0),
            (2.0 * scale).max(1.0) as i32,
            imgproc::LINE_AA,
            false,
        )
        .cv("draw text")?;
    }
    write_image(path, &img)
}
