//! `--target`, `--marker-id`, `--dictionary` and `--points`: how `process`, `live` and
//! `inspect` are told which target to find in the desired image (by default: whatever it
//! shows).

use anyhow::bail;
use avs::closed_loop::Measure;
use avs_core::control::ControllerKind;
use avs_core::geometry::PixelPoint;
use avs_vision::fiducial::{DiskPrior, MarkerDictionary, MarkerPrior, TargetError, TargetPrior};
use avs_vision::pipeline::TeachError;
use std::path::Path;

/// What the command line says of the target.
#[derive(Debug, Clone, clap::Args)]
pub struct TargetChoice {
    /// `auto` (find it in the desired image), `disks` (four dots), `marker`, or a TOML
    /// file with a `[target]` table (the scenario's keys).
    #[arg(long, default_value = "auto")]
    pub target: String,
    /// The marker's id (implies a marker; default: the one nearest the image centre).
    #[arg(long)]
    pub marker_id: Option<u32>,
    /// The marker's dictionary, e.g. `apriltag_36h11` or `DICT_4X4_50` (implies a
    /// marker; default: every predefined one).
    #[arg(long, value_parser = parse_dictionary)]
    pub dictionary: Option<MarkerDictionary>,
    /// Rough pixel positions of `O_1..O_4` in the desired image, `u1,v1,u2,v2,u3,v3,u4,v4`:
    /// they pick the target (and its labels, in that order).
    #[arg(long, value_parser = parse_points, allow_hyphen_values = true)]
    pub points: Option<Points>,
}

/// Four pixel positions.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Points(pub [PixelPoint; 4]);

/// `u1,v1,...,u4,v4`.
pub fn parse_points(text: &str) -> Result<Points, String> {
    let values: Vec<f64> = text
        .split(',')
        .map(|s| {
            s.trim()
                .parse::<f64>()
                .map_err(|_| format!("'{}' is not a number", s.trim()))
        })
        .collect::<Result<_, _>>()?;
    if values.len() != 8 {
        return Err(format!(
            "8 numbers are needed (u1,v1,...,u4,v4), {} given",
            values.len()
        ));
    }
    if !values.iter().all(|v| v.is_finite()) {
        return Err("the positions must be finite".into());
    }
    Ok(Points(
        [0, 1, 2, 3].map(|k| PixelPoint::new(values[2 * k], values[2 * k + 1])),
    ))
}

/// A dictionary's name, ours (`apriltag_36h11`) or OpenCV's (`DICT_4X4_50`).
pub fn parse_dictionary(name: &str) -> Result<MarkerDictionary, String> {
    MarkerDictionary::parse(name).ok_or_else(|| {
        let names: Vec<&str> = MarkerDictionary::ALL.iter().map(|d| d.name()).collect();
        format!("not a predefined dictionary ({})", names.join(", "))
    })
}

impl TargetChoice {
    /// The prior these flags describe.
    pub fn prior(&self) -> anyhow::Result<TargetPrior> {
        let dictionary = self.dictionary;
        let marker_flags = dictionary.is_some() || self.marker_id.is_some();
        let marker = || {
            TargetPrior::Marker(MarkerPrior {
                dictionary,
                id: self.marker_id,
            })
        };
        Ok(match self.target.as_str() {
            "auto" if marker_flags => marker(),
            "auto" => TargetPrior::Auto,
            "marker" => marker(),
            "disks" if marker_flags => bail!("--marker-id and --dictionary are for markers, not --target disks"),
            "disks" => TargetPrior::Disks(DiskPrior::default()),
            file => {
                let prior = avs_sim::scenario::target_file(Path::new(file))?;
                match prior {
                    TargetPrior::Marker(m) => TargetPrior::Marker(MarkerPrior {
                        dictionary: dictionary.or(m.dictionary),
                        id: self.marker_id.or(m.id),
                    }),
                    _ if marker_flags => bail!("--marker-id and --dictionary are for markers; {file} describes dots"),
                    other => other,
                }
            }
        })
    }

    /// The points given, if any.
    pub fn points(&self) -> Option<&[PixelPoint; 4]> {
        self.points.as_ref().map(|p| &p.0)
    }
}

/// What to tell a user whose desired image did not teach: how to choose the target.
pub fn how_to_choose(error: &TeachError, live: bool) -> &'static str {
    let TeachError::Target(e) = error;
    how_to_choose_target(e, live)
}

/// [`how_to_choose`] for the target stage's own error.
pub fn how_to_choose_target(error: &TargetError, live: bool) -> &'static str {
    match error {
        TargetError::Ambiguous(_) if live => {
            "; choose one by clicking its four points in the window, or with --points u1,v1,u2,v2,u3,v3,u4,v4"
        }
        TargetError::Ambiguous(_) => "; choose one with --points u1,v1,u2,v2,u3,v3,u4,v4 (rough positions in the desired image)",
        TargetError::NothingFound(_) | TargetError::NotFound { .. } => {
            "; describe the target with --target FILE.toml, or pick its four points with --points u1,v1,u2,v2,u3,v3,u4,v4"
        }
        _ => "",
    }
}

/// `--controller NAME`.
pub fn parse_controller(s: &str) -> Result<ControllerKind, String> {
    ControllerKind::parse(s).ok_or_else(|| {
        let names: Vec<&str> = ControllerKind::ALL.iter().map(|k| k.name()).collect();
        format!("unknown controller '{s}' (one of: {})", names.join(", "))
    })
}

/// `--measure ideal|pixels`.
pub fn parse_measure(s: &str) -> Result<Measure, String> {
    match s {
        "ideal" => Ok(Measure::Ideal),
        "pixels" => Ok(Measure::Pixels),
        _ => Err(format!("unknown measure '{s}' (ideal or pixels)")),
    }
}

/// `samples` or `exact-area` (`--anti-aliasing`).
pub fn parse_anti_aliasing(s: &str) -> Result<avs_sim::AntiAliasing, String> {
    match s {
        "samples" => Ok(avs_sim::AntiAliasing::Samples),
        "exact-area" => Ok(avs_sim::AntiAliasing::ExactArea),
        _ => Err(format!("unknown anti-aliasing '{s}' (samples or exact-area)")),
    }
}
