//! `avs inspect` through the binary: a rendered desired view against its ground truth, and
//! a real photograph of AprilTags against the detections listed beside it.

mod binary;
use binary::{avs, no_panic, succeeds, temp_dir};

use avs::geometry::{Conditioning, Mat3, Vec3};
use avs::sim::oracle::visible_family_lengths;
use avs::vanishing::families::sphere_angle;
use serde_json::Value;
use std::path::{Path, PathBuf};

/// Visible edge length a world family needs to count as in view, px.
const IN_VIEW_PX: f64 = 300.0;
/// Rendered target points: within this of the truth, px.
const POINT_TOLERANCE_PX: f64 = 0.05;
/// A reported vanishing point matches a true one within this many of its standard
/// deviations, plus a floor for the renderer's own bias, degrees (conditioned sphere).
const VP_SIGMAS: f64 = 5.0;
const VP_FLOOR_DEG: f64 = 0.02;
/// The photograph's tag corners: within this of the listed ones, px.
const CORNER_TOLERANCE_PX: f64 = 0.5;

/// `avs inspect ARGS... --json`, parsed.
fn inspect_json(image: &Path, extra: &[&str]) -> Value {
    let stdout = succeeds(avs().arg("inspect").arg(image).arg("--json").args(extra));
    assert_eq!(
        stdout.trim().lines().count(),
        1,
        "one JSON object on one line: {stdout}"
    );
    serde_json::from_str(&stdout).unwrap_or_else(|e| panic!("not JSON ({e}): {stdout}"))
}

/// `avs render --scenario default` at the desired pose only: its folder.
fn render_default(dir: &Path) -> PathBuf {
    let poses = dir.join("poses.csv");
    std::fs::write(&poses, "t,x,y,z,rx_deg,ry_deg,rz_deg\n0,0,0,0,0,0,0\n").unwrap();
    let out_dir = dir.join("render");
    let out = avs()
        .args(["render", "--scenario", "default", "--out"])
        .arg(&out_dir)
        .arg("--poses")
        .arg(&poses)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    out_dir
}

/// `p1u..p4v` of `truth.csv`'s first row (the desired pose, as rendered).
fn true_points(dir: &Path) -> [[f64; 2]; 4] {
    let text = std::fs::read_to_string(dir.join("truth.csv")).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let row: Vec<f64> = lines.next().unwrap().split(',').map(|x| x.parse().unwrap()).collect();
    let col = |name: &str| row[header.iter().position(|h| *h == name).unwrap()];
    [1, 2, 3, 4].map(|i| [col(&format!("p{i}u")), col(&format!("p{i}v"))])
}

/// `A` from `camera.json`.
fn true_matrix(dir: &Path) -> Mat3 {
    let camera: Value = serde_json::from_str(&std::fs::read_to_string(dir.join("camera.json")).unwrap()).unwrap();
    let a: Vec<f64> = camera["a"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect();
    Mat3::new(a[0], a[1], a[3], 0.0, a[2], a[4], 0.0, 0.0, 1.0)
}

fn vec3(v: &Value) -> Vec3 {
    let x: Vec<f64> = v.as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect();
    Vec3::new(x[0], x[1], x[2])
}

/// The default scenario's desired view: the target to 0.05 px of the truth, a family for
/// every alcove family in view at its true vanishing point (in the target's plane exactly
/// when its direction is), modes a and b; every JSON field; the annotated image.
#[test]
fn inspect_a_rendered_desired_view_against_the_truth() {
    let dir = temp_dir("inspect-render");
    let rendered = render_default(&dir);
    let out = dir.join("out");
    let report = inspect_json(&rendered.join("desired.png"), &["--out", out.to_str().unwrap()]);
    assert!(out.join("inspect.png").exists(), "inspect.png not written");

    assert_eq!(report["image"]["width"], 640);
    assert_eq!(report["image"]["height"], 480);
    let target = &report["target"];
    assert_eq!(target["found"], true, "{target}");
    assert_eq!(target["kind"], "disks");
    assert!(target["description"].as_str().unwrap().contains("dots"), "{target}");
    assert_eq!(target["plane_line"], "parallelogram");
    let truth = true_points(&rendered);
    let mut worst = 0.0f64;
    for (k, p) in target["points"].as_array().unwrap().iter().enumerate() {
        let (u, v) = (p[0].as_f64().unwrap(), p[1].as_f64().unwrap());
        worst = worst.max((u - truth[k][0]).hypot(v - truth[k][1]));
    }
    eprintln!("target points: worst {worst:.4} px from the truth");
    assert!(worst <= POINT_TOLERANCE_PX, "a target point is {worst:.4} px off");

    let families = report["families"].as_array().unwrap();
    for f in families {
        for key in ["vanishing_point", "sigma_deg", "segments", "support_px", "in_plane"] {
            assert!(!f[key].is_null(), "family without {key}: {f}");
        }
    }
    let support: Vec<f64> = families.iter().map(|f| f["support_px"].as_f64().unwrap()).collect();
    assert!(
        support.windows(2).all(|w| w[0] >= w[1]),
        "not strongest first: {support:?}"
    );
    check_families_against_the_world(&rendered, families);

    let modes: Vec<&str> = report["modes"]
        .as_array()
        .unwrap()
        .iter()
        .map(|m| m.as_str().unwrap())
        .collect();
    assert!(
        modes.contains(&"a") && modes.contains(&"b"),
        "modes {modes:?}: {}",
        report["missing"]
    );
    assert_eq!(report["missing"].is_null(), modes.len() == 3, "{report}");
    let check = &report["self_check"];
    assert_eq!(check["mode"], "b", "{check}");
    assert_eq!(check["mislabelled"], 0, "{check}");
    assert!(check["theta_bar_deg"].as_f64().unwrap().abs() < 1e-6, "{check}");

    // The human report says the same.
    let text = succeeds(avs().arg("inspect").arg(rendered.join("desired.png")));
    assert!(text.contains("R_bar modes: a, b"), "{text}");
    assert!(text.contains(target["description"].as_str().unwrap()), "{text}");
}

/// Every world family with `IN_VIEW_PX` of visible edges is reported at its true
/// vanishing point `A R d`, in the target's plane exactly when `d` is.
fn check_families_against_the_world(rendered: &Path, families: &[Value]) {
    let scenario = avs::scenario::Scenario::load("default").unwrap();
    let world = scenario.world().unwrap();
    let camera = scenario.true_camera();
    let a = true_matrix(rendered);
    let conditioning = Conditioning::for_image(640, 480);
    let pose = &world.desired_from_world;
    let (normal, _) = world.target_plane_in_desired();
    let lengths = visible_family_lengths(&world, &camera, pose, 5.0);
    let mut in_view = 0;
    for (family, length) in world.families.iter().zip(&lengths) {
        if *length < IN_VIEW_PX {
            continue;
        }
        in_view += 1;
        let d = pose.transform_direction(&family.direction_in_world);
        let truth = conditioning.apply(&(a * d));
        let (angle, sigma, reported) = families
            .iter()
            .map(|f| {
                let v = conditioning.apply(&vec3(&f["vanishing_point"]));
                (
                    sphere_angle(&v, &truth).to_degrees(),
                    f["sigma_deg"].as_f64().unwrap(),
                    f,
                )
            })
            .min_by(|x, y| x.0.total_cmp(&y.0))
            .unwrap_or_else(|| panic!("no family reported for {}", family.name));
        eprintln!(
            "family {:<14} {length:6.0} px in view: reported {angle:.4} deg from the truth (sigma {sigma:.4})",
            family.name
        );
        assert!(
            angle <= VP_SIGMAS * sigma + VP_FLOOR_DEG,
            "{}: nearest reported family {angle:.4} deg off (sigma {sigma:.4})",
            family.name
        );
        let in_plane = d.dot(&normal).abs() < 1e-9;
        assert_eq!(reported["in_plane"], in_plane, "{}: {reported}", family.name);
    }
    assert!(in_view >= 3, "only {in_view} alcove families in view");
    assert!(
        families.len() >= in_view,
        "{} families reported, {in_view} in view",
        families.len()
    );
}

// ---------------------------------------------------------------------------------------
// A real photograph

/// ViSP's sample images (Debian package `visp-images-data`).
const VISP_IMAGES: &str = "/usr/share/visp-images-data/ViSP-images";

/// AprilTag's pixel coordinates put a pixel's centre at `+0.5` of its index (its
/// quadrilateral fit adds 0.5 "for pixel centre bias"); ours and OpenCV's put it at the
/// index. A corner listed at `(x, y)` is at `(x - 0.5, y - 0.5)` here.
const APRILTAG_PIXEL_ORIGIN: f64 = 0.5;

fn apriltag_dir() -> PathBuf {
    let dir = Path::new(VISP_IMAGES).join("AprilTag");
    assert!(
        dir.join("AprilTag.pgm").exists(),
        "{} is missing: the real-image tests need the Debian package visp-images-data; \
         run `make test` or `scripts/setup.sh`, which install it",
        dir.display()
    );
    dir
}

/// The tags of `ground_truth_detection.txt`: `36h11_id:_N`, then four corners, each a line
/// of two numbers. They are (row, column): the second number runs to 454 and the first
/// only to 280 in a 640x480 image whose tags cover its upper left, and plotted as
/// (column, row) the corners sit on the tags' outer corners, while plotted as (x, y) most
/// fall on the bare desk below the sheet.
fn listed_tags(dir: &Path) -> Vec<(u32, Vec<[f64; 2]>)> {
    let text = std::fs::read_to_string(dir.join("ground_truth_detection.txt")).unwrap();
    let mut tags: Vec<(u32, Vec<[f64; 2]>)> = Vec::new();
    for line in text.lines().map(str::trim).filter(|l| !l.is_empty()) {
        if let Some(id) = line.strip_prefix("36h11_id:_") {
            tags.push((id.parse().unwrap(), Vec::new()));
            continue;
        }
        let rc: Vec<f64> = line.split_whitespace().map(|x| x.parse().unwrap()).collect();
        assert_eq!(rc.len(), 2, "not a corner: {line}");
        let corner = [rc[1] - APRILTAG_PIXEL_ORIGIN, rc[0] - APRILTAG_PIXEL_ORIGIN];
        tags.last_mut().expect("a corner before any tag").1.push(corner);
    }
    tags
}

/// Per listed corner, the distance to the reported one, for the cyclic order (either
/// direction around) that fits best.
fn corner_errors(reported: &[[f64; 2]; 4], listed: &[[f64; 2]]) -> [f64; 4] {
    let mut best = [f64::INFINITY; 4];
    for reverse in [false, true] {
        for shift in 0..4 {
            let errors = [0, 1, 2, 3].map(|k| {
                let j = if reverse { (4 + shift - k) % 4 } else { (k + shift) % 4 };
                (reported[j][0] - listed[k][0]).hypot(reported[j][1] - listed[k][1])
            });
            if errors.iter().sum::<f64>() < best.iter().sum::<f64>() {
                best = errors;
            }
        }
    }
    best
}

/// Every one of the twelve tags is found by its id, each corner within 0.5 px of the
/// listed one.
#[test]
fn inspect_finds_every_apriltag_of_a_photograph() {
    let dir = apriltag_dir();
    let image = dir.join("AprilTag.pgm");
    let tags = listed_tags(&dir);
    assert_eq!(tags.len(), 12, "twelve tags listed");
    let mut errors: Vec<(f64, u32)> = Vec::new();
    for (id, listed) in &tags {
        assert_eq!(listed.len(), 4, "tag {id}: four corners listed");
        let report = inspect_json(&image, &["--marker-id", &id.to_string()]);
        let target = &report["target"];
        assert_eq!(target["found"], true, "tag {id}: {target}");
        assert_eq!(target["kind"], "marker");
        assert_eq!(target["description"], format!("marker apriltag_36h11 id {id}"));
        let points: Vec<[f64; 2]> = target["points"]
            .as_array()
            .unwrap()
            .iter()
            .map(|p| [p[0].as_f64().unwrap(), p[1].as_f64().unwrap()])
            .collect();
        let reported: [[f64; 2]; 4] = points.try_into().unwrap();
        errors.extend(corner_errors(&reported, listed).map(|e| (e, *id)));
    }
    errors.sort_by(|a, b| a.0.total_cmp(&b.0));
    let median = 0.5 * (errors[errors.len() / 2 - 1].0 + errors[errors.len() / 2].0);
    let (worst, worst_id) = errors[errors.len() - 1];
    eprintln!(
        "{} corners of {} tags: median {median:.3} px, worst {worst:.3} px (tag {worst_id}) from the listed ones",
        errors.len(),
        tags.len()
    );
    assert_eq!(errors.len(), 48);
    assert!(
        worst <= CORNER_TOLERANCE_PX,
        "tag {worst_id}: a corner is {worst:.3} px off"
    );
}

/// An id that is not there: no target, one line naming the ids seen; the families and mode
/// (a) are still reported, modes b and c say they need the target.
#[test]
fn inspect_says_which_markers_it_sees_when_the_id_is_absent() {
    let image = apriltag_dir().join("AprilTag.pgm");
    let report = inspect_json(&image, &["--marker-id", "99"]);
    let target = &report["target"];
    assert_eq!(target["found"], false, "{target}");
    let reason = target["reason"].as_str().unwrap();
    assert_eq!(reason.lines().count(), 1, "{reason}");
    assert!(
        reason.contains("marker id 99") && reason.contains("not found"),
        "{reason}"
    );
    let ids: Vec<String> = (8..=19).map(|i| i.to_string()).collect();
    assert!(
        reason.contains(&format!("apriltag_36h11 ids {}", ids.join(", "))),
        "{reason}"
    );
    assert!(!report["families"].as_array().unwrap().is_empty());
    let modes = report["modes"].as_array().unwrap();
    assert!(!modes.iter().any(|m| m == "b" || m == "c"), "{modes:?}");
    assert!(
        report["missing"]
            .as_str()
            .unwrap()
            .contains("no target: modes b and c need it"),
        "{report}"
    );

    let text = succeeds(avs().arg("inspect").arg(&image).args(["--marker-id", "99"]));
    assert!(
        text.lines().any(|l| l.starts_with("target: not found: marker id 99")),
        "{text}"
    );
}

/// An image that cannot be read: non-zero exit, one line on standard error.
#[test]
fn inspect_of_an_unreadable_image_fails_in_one_line() {
    let dir = temp_dir("inspect-bad");
    let fake = dir.join("fake.png");
    std::fs::write(&fake, b"not an image").unwrap();
    for path in [fake, dir.join("missing.png")] {
        let out = avs().arg("inspect").arg(&path).arg("--json").output().unwrap();
        no_panic(&out);
        assert!(!out.status.success(), "{}: succeeded", path.display());
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(stderr.trim().lines().count(), 1, "{stderr}");
        assert!(stderr.contains(path.file_name().unwrap().to_str().unwrap()), "{stderr}");
        assert!(
            out.stdout.is_empty(),
            "stdout: {}",
            String::from_utf8_lossy(&out.stdout)
        );
    }
}
