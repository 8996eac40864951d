//! Marker dictionaries from OpenCV's `aruco` module.

use super::{CvContext, CvError};
use avs_core::design::MarkerBits;
use avs_core::design::MarkerDictionary;
use avs_core::geometry::PixelPoint;
use image::GrayImage;
use opencv::core::{Mat, MatTraitConst, Point2f, Vector};
use opencv::{aruco, prelude::*};

fn dictionary_name(d: MarkerDictionary) -> aruco::PREDEFINED_DICTIONARY_NAME {
    match d {
        MarkerDictionary::Aruco4x4_50 => aruco::PREDEFINED_DICTIONARY_NAME::DICT_4X4_50,
        MarkerDictionary::Aruco4x4_100 => aruco::PREDEFINED_DICTIONARY_NAME::DICT_4X4_100,
        MarkerDictionary::Aruco4x4_250 => aruco::PREDEFINED_DICTIONARY_NAME::DICT_4X4_250,
        MarkerDictionary::Aruco4x4_1000 => aruco::PREDEFINED_DICTIONARY_NAME::DICT_4X4_1000,
        MarkerDictionary::Aruco5x5_50 => aruco::PREDEFINED_DICTIONARY_NAME::DICT_5X5_50,
        MarkerDictionary::Aruco5x5_100 => aruco::PREDEFINED_DICTIONARY_NAME::DICT_5X5_100,
        MarkerDictionary::Aruco5x5_250 => aruco::PREDEFINED_DICTIONARY_NAME::DICT_5X5_250,
        MarkerDictionary::Aruco5x5_1000 => aruco::PREDEFINED_DICTIONARY_NAME::DICT_5X5_1000,
        MarkerDictionary::Aruco6x6_50 => aruco::PREDEFINED_DICTIONARY_NAME::DICT_6X6_50,
        MarkerDictionary::Aruco6x6_100 => aruco::PREDEFINED_DICTIONARY_NAME::DICT_6X6_100,
        MarkerDictionary::Aruco6x6_250 => aruco::PREDEFINED_DICTIONARY_NAME::DICT_6X6_250,
        MarkerDictionary::Aruco6x6_1000 => aruco::PREDEFINED_DICTIONARY_NAME::DICT_6X6_1000,
        MarkerDictionary::Aruco7x7_50 => aruco::PREDEFINED_DICTIONARY_NAME::DICT_7X7_50,
        MarkerDictionary::Aruco7x7_100 => aruco::PREDEFINED_DICTIONARY_NAME::DICT_7X7_100,
        MarkerDictionary::Aruco7x7_250 => aruco::PREDEFINED_DICTIONARY_NAME::DICT_7X7_250,
        MarkerDictionary::Aruco7x7_1000 => aruco::PREDEFINED_DICTIONARY_NAME::DICT_7X7_1000,
        MarkerDictionary::ArucoOriginal => aruco::PREDEFINED_DICTIONARY_NAME::DICT_ARUCO_ORIGINAL,
        MarkerDictionary::AprilTag16h5 => aruco::PREDEFINED_DICTIONARY_NAME::DICT_APRILTAG_16h5,
        MarkerDictionary::AprilTag25h9 => aruco::PREDEFINED_DICTIONARY_NAME::DICT_APRILTAG_25h9,
        MarkerDictionary::AprilTag36h10 => aruco::PREDEFINED_DICTIONARY_NAME::DICT_APRILTAG_36h10,
        MarkerDictionary::AprilTag36h11 => aruco::PREDEFINED_DICTIONARY_NAME::DICT_APRILTAG_36h11,
    }
}

/// Errors getting a marker.
#[derive(Debug, thiserror::Error)]
pub enum MarkerError {
    /// OpenCV failed.
    #[error(transparent)]
    Cv(#[from] CvError),
    /// The id is not in the dictionary.
    #[error("marker id {id} is not in the dictionary (it has {size} markers)")]
    BadId {
        /// Requested id.
        id: u32,
        /// Dictionary size.
        size: i32,
    },
}

/// A drawn marker's cell is black when its gray level is under this.
const BLACK_BELOW: u8 = 128;
/// Nested marker candidates are kept down to this distance, as a fraction of the
/// perimeter (OpenCV's default is 0.05).
const MIN_MARKER_DISTANCE_RATE: f64 = 0.01;

/// The cells of marker `id` (one-cell black border included), as OpenCV draws it.
pub fn marker_bits(dictionary: MarkerDictionary, id: u32) -> Result<MarkerBits, MarkerError> {
    let dict = aruco::get_predefined_dictionary(dictionary_name(dictionary)).cv("get_predefined_dictionary")?;
    let size = dict.bytes_list().rows();
    if id as i32 >= size {
        return Err(MarkerError::BadId { id, size });
    }
    let cells = (dict.marker_size() + 2) as usize;
    let mut img = Mat::default();
    // One pixel per cell: OpenCV draws each cell as a uniform square.
    aruco::draw_marker(&dict, id as i32, cells as i32, &mut img, 1).cv("draw_marker")?;
    let mut black = Vec::with_capacity(cells * cells);
    for r in 0..cells as i32 {
        for c in 0..cells as i32 {
            black.push(*img.at_2d::<u8>(r, c).cv("marker pixel")? < BLACK_BELOW);
        }
    }
    Ok(MarkerBits { cells, black })
}

/// How many markers the dictionary has (ids `0..size`).
pub fn dictionary_size(dictionary: MarkerDictionary) -> Result<usize, CvError> {
    let dict = aruco::get_predefined_dictionary(dictionary_name(dictionary)).cv("get_predefined_dictionary")?;
    Ok(dict.bytes_list().rows().max(0) as usize)
}

/// Cells per side of the dictionary's markers, one-cell black border included.
pub(crate) fn marker_cells(dictionary: MarkerDictionary) -> Result<usize, CvError> {
    let dict = aruco::get_predefined_dictionary(dictionary_name(dictionary)).cv("get_predefined_dictionary")?;
    Ok((dict.marker_size() + 2) as usize)
}

/// Every marker of `dictionary` in `image`: id and the four outer corners in the
/// dictionary's order (clockwise on screen from the marker's top-left). Corners are
/// OpenCV's contour-polygon estimates, good to about half a pixel; refine them.
pub(crate) fn detect_markers(
    image: &GrayImage,
    dictionary: MarkerDictionary,
) -> Result<Vec<(u32, [PixelPoint; 4])>, CvError> {
    detect_markers_with(image, dictionary, None)
}

/// [`detect_markers`] with OpenCV's `errorCorrectionRate` set (`None`: its default, 0.6).
pub(crate) fn detect_markers_with(
    image: &GrayImage,
    dictionary: MarkerDictionary,
    error_correction_rate: Option<f64>,
) -> Result<Vec<(u32, [PixelPoint; 4])>, CvError> {
    let dict = aruco::get_predefined_dictionary(dictionary_name(dictionary)).cv("get_predefined_dictionary")?;
    let src = super::blobs::borrow_mat(image)?;
    let mut corners: Vector<Vector<Point2f>> = Vector::new();
    let mut ids: Vector<i32> = Vector::new();
    let mut params = aruco::DetectorParameters::create().cv("DetectorParameters")?;
    // A light marker on a dark plate (every cell inverted) is a marker too.
    params.set_detect_inverted_marker(true);
    params.set_corner_refinement_method(aruco::CORNER_REFINE_NONE);
    // A marker printed with a one-cell white margin on a darker surface gives two nested
    // quadrilaterals a cell apart. The default (5% of the perimeter, i.e. a fifth of a
    // side) drops the inner one, which is the marker; keep both and let decoding decide.
    params.set_min_marker_distance_rate(MIN_MARKER_DISTANCE_RATE);
    if let Some(rate) = error_correction_rate {
        params.set_error_correction_rate(rate);
    }
    let mut rejected: Vector<Vector<Point2f>> = Vector::new();
    aruco::detect_markers(&src, &dict, &mut corners, &mut ids, &params, &mut rejected).cv("detectMarkers")?;
    let mut out = Vec::with_capacity(ids.len());
    for (id, c) in ids.iter().zip(corners.iter()) {
        if id < 0 || c.len() != 4 {
            continue;
        }
        let p = |i: usize| c.get(i).map(|q| PixelPoint::new(q.x as f64, q.y as f64));
        out.push((
            id as u32,
            [
                p(0).cv("corner")?,
                p(1).cv("corner")?,
                p(2).cv("corner")?,
                p(3).cv("corner")?,
            ],
        ));
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn apriltag_has_a_black_border_and_inner_bits() {
        let bits = marker_bits(MarkerDictionary::AprilTag36h11, 7).unwrap();
        assert_eq!(bits.cells, 8);
        let n = bits.cells;
        for i in 0..n {
            assert!(bits.black[i] && bits.black[(n - 1) * n + i] && bits.black[i * n] && bits.black[i * n + n - 1]);
        }
        let inner_white = (1..n - 1)
            .flat_map(|r| (1..n - 1).map(move |c| (r, c)))
            .filter(|&(r, c)| !bits.black[r * n + c])
            .count();
        assert!(inner_white > 5 && inner_white < 31, "{inner_white}");
        assert!(marker_bits(MarkerDictionary::Aruco4x4_50, 50).is_err());
    }
}
