//! What the chain sees in one image taken as the desired view (`avs inspect`): the target,
//! the line families, and which ways of forming `R_bar` the scene allows.
//!
//! ```text
//!  image -> fiducial::teach          the target, or why not
//!        -> vanishing::Reference   families, in-plane or not (the target's l*)
//!        -> the modes' rules       as the estimator applies them (correspond.rs, rotation.rs),
//!                                  on each family paired with itself
//!        -> vanishing::Estimator   the image as both desired and current: the mode it forms
//! ```
//!
//! **The rules.** Only a family known to `max_pair_sigma` is ever labelled (*usable*).
//! Mode (a) needs four usable families whose directions fix `G_inf` (no three coplanar):
//! the DLT of [`rotation::g_inf_from_pairs`] on them must be determined and a conjugate
//! rotation. Without the target its labelling seeds only draw from the strongest
//! `SEED_REFERENCE_FAMILIES` (5); with it, off-plane families are labelled only by mode (b)'s
//! seeds. Mode (b) needs the target's plane line and two usable off-plane families, one of
//! them (paired with itself) known to `strong_sigma`, and [`rotation::plane_solution`] on
//! them must be determined, physical and a rotation. Mode (c) needs the plane line and one
//! usable off-plane family for which [`rotation::single_pair_solutions`] has a root.

use crate::fiducial::{self, TargetError, TargetModel, TargetPrior};
use crate::pipeline::Params;
use crate::vanishing::correspond::{vanishing_pair, SEED_REFERENCE_FAMILIES};
use crate::vanishing::families::sphere_angle;
use crate::vanishing::rotation::{self, Pair, RotationError, RotationSurrogate};
use crate::vanishing::{self, Estimate, Estimator, FamilyStatus, Mode, Reference, TargetPlane, VanishingError};
use avs_core::geometry::{Mat3, PixelPoint, Vec3};
use image::GrayImage;

/// Families mode (a) needs.
pub(crate) const MODE_A_FAMILIES: usize = 4;
/// Off-plane families mode (b) needs.
pub(crate) const MODE_B_OFF_PLANE: usize = 2;

/// Everything `avs inspect` reports of one image.
#[derive(Debug)]
pub struct Inspection {
    /// Width and height, px.
    pub size: (u32, u32),
    /// The target as it would be taught, or why not.
    pub target: Result<TargetModel, TargetError>,
    /// The image's line families (in-plane flags from the target's plane line), or why not.
    pub reference: Result<Reference, VanishingError>,
    /// Which modes the rules allow.
    pub support: ModeSupport,
    /// The estimator run on the image as both desired and current (`None` without families).
    pub self_check: Option<SelfCheck>,
}

/// Per mode: supported, or what is missing.
#[derive(Debug, Clone, PartialEq)]
pub struct ModeSupport {
    /// Mode (a), the paper's.
    pub paper: Result<(), Missing>,
    /// Mode (b), target plane and two off-plane families.
    pub plane: Result<(), Missing>,
    /// Mode (c), target plane and one off-plane family.
    pub single: Result<(), Missing>,
}

impl ModeSupport {
    /// The three modes with their verdicts, in the order a, b, c.
    pub fn each(&self) -> [(Mode, &Result<(), Missing>); 3] {
        [
            (Mode::Paper, &self.paper),
            (Mode::Plane, &self.plane),
            (Mode::Single, &self.single),
        ]
    }

    /// The supported modes, in the order a, b, c.
    pub fn supported(&self) -> Vec<Mode> {
        self.each()
            .into_iter()
            .filter(|(_, r)| r.is_ok())
            .map(|(m, _)| m)
            .collect()
    }
}

/// The letter of a mode: `a`, `b` or `c`.
pub fn mode_letter(mode: Mode) -> &'static str {
    match mode {
        Mode::Paper => "a",
        Mode::Plane => "b",
        Mode::Single => "c",
    }
}

/// What a mode lacks in this scene.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Missing {
    /// No target was found.
    #[error("no target: modes b and c need it")]
    NoTarget,
    /// The target's plane line is not known.
    #[error("the target's plane line is unknown")]
    NoPlaneLine,
    /// The line families could not be measured at all.
    #[error("no line families ({0})")]
    NoFamilies(String),
    /// Too few usable families.
    #[error("{}", too_few(*.usable, *.found, *.limit_deg))]
    TooFewFamilies {
        /// Usable families (the ones that count).
        usable: usize,
        /// Families found.
        found: usize,
        /// The uncertainty a family must be known to, degrees.
        limit_deg: f64,
    },
    /// Every usable family lies in the target's plane.
    #[error("no line off the target's plane")]
    NoOffPlane,
    /// One off-plane family only.
    #[error("one off-plane direction only")]
    OneOffPlane,
    /// No off-plane family is certain enough to seed mode (b)'s labelling.
    #[error(
        "no off-plane vanishing point certain enough to seed the labelling ({best_deg:.2} deg, {limit_deg:.2} needed)"
    )]
    NoStrongOffPlane {
        /// The most certain off-plane pair, degrees.
        best_deg: f64,
        /// What a seed needs, degrees.
        limit_deg: f64,
    },
    /// Mode (c)'s conjugate-rotation constraint has no physical root for any off-plane family.
    #[error("no off-plane family gives mode c a physical conjugate rotation")]
    NoSingleRoot,
    /// The directions do not fix the rotation (the DLT's conditioning ratio).
    #[error("the families' directions are coplanar or collinear (conditioning {0:.1e})")]
    Coplanar(f64),
    /// The solution is not a physical conjugate rotation.
    #[error("{0}")]
    Rotation(RotationError),
}

fn too_few(usable: usize, found: usize, limit_deg: f64) -> String {
    match (usable, found) {
        (0, 0) => "no line families".into(),
        (u, f) if u == f => format!("only {u} families"),
        (u, f) => format!("only {u} families usable of {f} (a family is labelled when known to {limit_deg:.1} deg)"),
    }
}

/// The estimator on the image as both desired and current view.
#[derive(Debug)]
pub struct SelfCheck {
    /// Reference families labelled.
    pub labelled: usize,
    /// Of those, labelled as a family other than themselves.
    pub mislabelled: usize,
    /// The estimate (mode, modes (a) and (b) with their errors), or why none.
    pub estimate: Result<Estimate, VanishingError>,
}

/// Inspect `image` as a desired view: the target from `prior` and `points` (as
/// [`fiducial::teach()`] takes them), its line families and the modes they allow.
pub fn inspect(
    image: &GrayImage,
    prior: &TargetPrior,
    points: Option<&[PixelPoint; 4]>,
    params: &Params,
) -> Inspection {
    let target = fiducial::teach(image, prior, points, &params.fiducial);
    let plane = target.as_ref().ok().map(|m| TargetPlane {
        points: m.points,
        vanishing_line: m.vanishing_line,
    });
    let reference = Reference::from_image(image, plane, &params.vanishing);
    let support = match &reference {
        Ok(r) => mode_support(r, &params.vanishing),
        Err(e) => {
            let missing = Missing::NoFamilies(e.to_string());
            ModeSupport {
                paper: Err(missing.clone()),
                plane: Err(if plane.is_some() {
                    missing.clone()
                } else {
                    Missing::NoTarget
                }),
                single: Err(if plane.is_some() { missing } else { Missing::NoTarget }),
            }
        }
    };
    let self_check = reference
        .as_ref()
        .ok()
        .map(|r| self_check(image, r, plane.map(|p| p.points), &params.vanishing));
    Inspection {
        size: (image.width(), image.height()),
        target,
        reference,
        support,
        self_check,
    }
}

/// Whether a reference family can be labelled.
pub fn is_usable(family: &vanishing::Family, params: &vanishing::Params) -> bool {
    family.vanishing.sigma() <= params.max_pair_sigma.to_radians()
}

/// The modes' rules applied to `reference` as its own current view.
pub(crate) fn mode_support(reference: &Reference, params: &vanishing::Params) -> ModeSupport {
    let usable: Vec<usize> = (0..reference.families.len())
        .filter(|&i| is_usable(&reference.families[i].family, params))
        .collect();
    let off: Vec<usize> = usable
        .iter()
        .copied()
        .filter(|&i| !reference.families[i].in_plane)
        .collect();
    let labelling = off_plane_labelling(reference, &off, params);
    ModeSupport {
        paper: paper_support(reference, &usable, &off, labelling.clone(), params),
        plane: labelling.and_then(|l_star| plane_support(reference, &off, &l_star, params)),
        single: single_support(reference, &off, params),
    }
}

fn single_support(reference: &Reference, off: &[usize], params: &vanishing::Params) -> Result<(), Missing> {
    let l_star = plane_line(reference)?;
    if off.is_empty() {
        return Err(Missing::NoOffPlane);
    }
    let desired = desired_points(reference);
    let rooted = off.iter().any(|&i| {
        let pair = self_pair(reference, i);
        !rotation::single_pair_solutions(&Mat3::identity(), &l_star, &pair, &desired, params.max_defect).is_empty()
    });
    if rooted {
        Ok(())
    } else {
        Err(Missing::NoSingleRoot)
    }
}

/// The target's points in conditioned coordinates.
fn desired_points(reference: &Reference) -> Vec<Vec3> {
    reference
        .target
        .map(|t| t.iter().map(|p| reference.conditioning.point(p)).collect())
        .unwrap_or_default()
}

fn plane_line(reference: &Reference) -> Result<Vec3, Missing> {
    match (reference.target, reference.vanishing_line) {
        (None, _) => Err(Missing::NoTarget),
        (Some(_), None) => Err(Missing::NoPlaneLine),
        (Some(_), Some(l)) => Ok(l),
    }
}

/// A family paired with itself.
fn self_pair(reference: &Reference, i: usize) -> Pair {
    let v = &reference.families[i].family.vanishing;
    vanishing_pair(v, v)
}

/// Whether mode (b)'s seeds can label the off-plane families `off`: the plane line, two of
/// them, one known to `strong_sigma`. Gives the plane line.
fn off_plane_labelling(reference: &Reference, off: &[usize], params: &vanishing::Params) -> Result<Vec3, Missing> {
    let l_star = plane_line(reference)?;
    match off.len() {
        0 => return Err(Missing::NoOffPlane),
        1 => return Err(Missing::OneOffPlane),
        _ => {}
    }
    let best = off
        .iter()
        .map(|&i| self_pair(reference, i).sigma)
        .fold(f64::INFINITY, f64::min);
    if !(best <= params.strong_sigma.to_radians()) {
        return Err(Missing::NoStrongOffPlane {
            best_deg: best.to_degrees(),
            limit_deg: params.strong_sigma,
        });
    }
    Ok(l_star)
}

fn paper_support(
    reference: &Reference,
    usable: &[usize],
    off: &[usize],
    labelling: Result<Vec3, Missing>,
    params: &vanishing::Params,
) -> Result<(), Missing> {
    let too_few = |n: usize| Missing::TooFewFamilies {
        usable: n,
        found: reference.families.len(),
        limit_deg: params.max_pair_sigma,
    };
    let with_target = reference.target.is_some();
    let candidates: Vec<usize> = if with_target {
        // With the target, the off-plane families are labelled by mode (b)'s seeds only.
        let labelled_off = labelling.is_ok();
        usable
            .iter()
            .copied()
            .filter(|i| labelled_off || !off.contains(i))
            .collect()
    } else {
        usable
            .iter()
            .copied()
            .filter(|&i| i < SEED_REFERENCE_FAMILIES)
            .collect()
    };
    if usable.len() < MODE_A_FAMILIES {
        return Err(too_few(usable.len()));
    }
    if candidates.len() < MODE_A_FAMILIES {
        return Err(match labelling {
            Err(why) if with_target => why,
            _ => too_few(candidates.len()),
        });
    }
    let pairs: Vec<Pair> = candidates.iter().map(|&i| self_pair(reference, i)).collect();
    let g = rotation::g_inf_from_pairs(&pairs).map_err(as_missing)?;
    RotationSurrogate::from_conditioned(&g, &reference.conditioning, params.max_defect)
        .map(|_| ())
        .map_err(as_missing)
}

fn plane_support(
    reference: &Reference,
    off: &[usize],
    l_star: &Vec3,
    params: &vanishing::Params,
) -> Result<(), Missing> {
    debug_assert!(off.len() >= MODE_B_OFF_PLANE);
    let pairs: Vec<Pair> = off.iter().map(|&i| self_pair(reference, i)).collect();
    let desired = desired_points(reference);
    let (g_inf, homography) = rotation::plane_solution(&Mat3::identity(), l_star, &pairs).map_err(as_missing)?;
    if !rotation::is_physical(&g_inf, &homography, &desired) {
        return Err(Missing::Rotation(RotationError::NotPhysical));
    }
    RotationSurrogate::from_conditioned(&g_inf, &reference.conditioning, params.max_defect)
        .map(|_| ())
        .map_err(as_missing)
}

fn as_missing(e: RotationError) -> Missing {
    match e {
        RotationError::Degenerate(conditioning) => Missing::Coplanar(conditioning),
        other => Missing::Rotation(other),
    }
}

/// The estimator on `image` as both the desired view (`reference`) and the current one.
pub fn self_check(
    image: &GrayImage,
    reference: &Reference,
    target: Option<[PixelPoint; 4]>,
    params: &vanishing::Params,
) -> SelfCheck {
    // One image: detected on the spot.
    let params = vanishing::Params {
        detect_beside: 0,
        ..params.clone()
    };
    let mut estimator = Estimator::new(reference.clone(), params);
    let result = estimator.process(image, target.as_ref());
    let matched: Vec<(usize, usize)> = result
        .status
        .iter()
        .enumerate()
        .filter_map(|(r, s)| match s {
            FamilyStatus::Matched { current } => Some((r, *current)),
            FamilyStatus::Lost => None,
        })
        .collect();
    // A label is right when the current family is nearest its own reference family.
    let nearest = |v: &Vec3| {
        (0..reference.families.len()).min_by(|&a, &b| {
            let angle = |i: usize| sphere_angle(&reference.families[i].family.vanishing.direction, v);
            angle(a).total_cmp(&angle(b))
        })
    };
    let mislabelled = matched
        .iter()
        .filter(|&&(r, c)| result.families.get(c).and_then(|f| nearest(&f.vanishing.direction)) != Some(r))
        .count();
    SelfCheck {
        labelled: matched.len(),
        mislabelled,
        estimate: result.estimate,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::vanishing::{Family, VanishingPoint};

    /// A family whose vanishing point (conditioned) is `v`, known to `sigma_deg`.
    fn family(v: Vec3, sigma_deg: f64) -> Family {
        let v = v.normalize();
        let s = sigma_deg.to_radians();
        Family {
            vanishing: VanishingPoint {
                direction: v,
                covariance: (Mat3::identity() - v * v.transpose()) * (s * s),
            },
            segments: Vec::new(),
            support: 500.0,
            rms_normalized: 1.0,
        }
    }

    /// A frontal view of a target: its plane's vanishing line is the line at infinity, its
    /// in-plane directions `x` and `y` vanish there, the off-plane ones at finite points.
    const X: [f64; 3] = [1.0, 0.0, 0.0];
    const Y: [f64; 3] = [0.0, 1.0, 0.0];
    const DEPTH: [f64; 3] = [0.05, -0.02, 1.0];
    const SLANT: [f64; 3] = [-0.6, 0.3, 1.0];
    const SIGMA_DEG: f64 = 0.02;

    fn reference(directions: &[[f64; 3]], with_target: bool) -> Reference {
        let found = directions.iter().map(|d| family(Vec3::from(*d), SIGMA_DEG)).collect();
        let target = with_target.then(|| TargetPlane {
            points: [(220.0, 140.0), (420.0, 140.0), (420.0, 340.0), (220.0, 340.0)]
                .map(|(u, v)| PixelPoint::new(u, v)),
            vanishing_line: Some(Vec3::z()),
        });
        Reference::from_families(found, (640, 480), target, &vanishing::Params::default())
    }

    fn support(directions: &[[f64; 3]], with_target: bool) -> ModeSupport {
        mode_support(&reference(directions, with_target), &vanishing::Params::default())
    }

    #[test]
    fn two_in_plane_and_two_off_plane_directions_allow_every_mode() {
        let s = support(&[X, Y, DEPTH, SLANT], true);
        assert_eq!(s.supported(), vec![Mode::Paper, Mode::Plane, Mode::Single], "{s:?}");
    }

    #[test]
    fn one_off_plane_direction_allows_mode_c_only() {
        let s = support(&[X, Y, DEPTH], true);
        assert_eq!(s.supported(), vec![Mode::Single], "{s:?}");
        assert_eq!(s.plane, Err(Missing::OneOffPlane));
        assert_eq!(s.paper.as_ref().unwrap_err().to_string(), "only 3 families");
    }

    #[test]
    fn lines_of_the_target_plane_only_allow_no_mode() {
        let s = support(&[X, Y, [1.0, 1.0, 0.0], [1.0, -2.0, 0.0]], true);
        assert_eq!(s.plane, Err(Missing::NoOffPlane));
        assert_eq!(s.single, Err(Missing::NoOffPlane));
        assert!(matches!(s.paper, Err(Missing::Coplanar(_))), "{s:?}");
        assert_eq!(Missing::NoOffPlane.to_string(), "no line off the target's plane");
    }

    #[test]
    fn without_the_target_only_mode_a_is_possible() {
        let s = support(&[X, Y, DEPTH, SLANT], false);
        assert_eq!(s.supported(), vec![Mode::Paper], "{s:?}");
        assert_eq!(s.plane, Err(Missing::NoTarget));
        assert_eq!(
            s.single.as_ref().unwrap_err().to_string(),
            "no target: modes b and c need it"
        );
    }

    #[test]
    fn an_uncertain_family_does_not_count() {
        let mut r = reference(&[X, Y, DEPTH, SLANT], true);
        let uncertain = family(Vec3::from(SLANT), 2.0);
        r.families[3].family = uncertain;
        let s = mode_support(&r, &vanishing::Params::default());
        assert_eq!(s.supported(), vec![Mode::Single], "{s:?}");
        assert_eq!(s.plane, Err(Missing::OneOffPlane));
        assert_eq!(
            s.paper.unwrap_err().to_string(),
            "only 3 families usable of 4 (a family is labelled when known to 1.0 deg)"
        );
    }

    #[test]
    fn mode_a_with_the_target_needs_the_off_plane_labels_of_mode_b() {
        // Four families, but the one off-plane family is labelled by no seed of mode (b).
        let s = support(&[X, Y, [1.0, 1.0, 0.0], DEPTH], true);
        assert_eq!(s.paper, Err(Missing::OneOffPlane));
        assert_eq!(s.supported(), vec![Mode::Single]);
    }
}
