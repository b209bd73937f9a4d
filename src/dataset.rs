//! Stereo pairs on disk: a Middlebury scene folder (`view0.png`..`view6.png`: every pair i < j, 21 of
//! them, ground truth `disp1.png`/`disp5.png` for the pair 1-5), a folder with `left.png` and
//! `right.png` (and `disp_left.pfm`), a folder of such folders, or a YAML manifest
//! `pairs: [{left, right, gt_left?, gt_right?, gt_scale?, name?}]` with paths relative to it.
//! Ground truth is loaded for evaluation only; training never reads it.

use std::path::{Path, PathBuf};

use serde::Deserialize;

use crate::error::{Error, Result};
use crate::image_io::{load_disparity_png, load_pfm, load_rgb, DisparityMap, RgbImage};

/// Where a ground-truth disparity map comes from.
#[derive(Debug, Clone, PartialEq)]
pub enum GroundTruth {
    /// PNG, disparity = value * scale, 0 unknown.
    Png { path: PathBuf, scale: f32 },
    /// PFM float disparities, inf unknown.
    Pfm { path: PathBuf },
}

impl GroundTruth {
    fn from_path(path: PathBuf, scale: f32) -> Self {
        if path.extension().is_some_and(|e| e.eq_ignore_ascii_case("pfm")) {
            Self::Pfm { path }
        } else {
            Self::Png { path, scale }
        }
    }

    pub fn load(&self) -> Result<DisparityMap> {
        match self {
            Self::Png { path, scale } => load_disparity_png(path, *scale),
            Self::Pfm { path } => load_pfm(path),
        }
    }
}

#[derive(Debug, Clone, PartialEq)]
pub struct PairSpec {
    pub name: String,
    pub left: PathBuf,
    pub right: PathBuf,
    pub gt_left: Option<GroundTruth>,
    pub gt_right: Option<GroundTruth>,
}

/// A loaded pair, optionally rescaled.
#[derive(Debug, Clone)]
pub struct StereoSample {
    pub name: String,
    pub left: RgbImage,
    pub right: RgbImage,
    pub gt_left: Option<DisparityMap>,
    pub gt_right: Option<DisparityMap>,
}

impl StereoSample {
    /// Both views rounded to 8 bits a channel ([`RgbImage::quantised`]), as a camera or a bag
    /// delivers them to the node: what `sssmnet eval` and `sssmnet label` score, unless `--float`.
    /// A resized pair is otherwise between the levels, and the matcher and the network do better
    /// on it than on any frame the node receives (BENCHMARKS.md, "2026-12-25, Stop 40").
    pub fn quantised(self) -> Self {
        Self { left: self.left.quantised(), right: self.right.quantised(), ..self }
    }
}

#[derive(Deserialize)]
struct Manifest {
    pairs: Vec<ManifestPair>,
}

#[derive(Deserialize)]
struct ManifestPair {
    name: Option<String>,
    left: PathBuf,
    right: PathBuf,
    gt_left: Option<PathBuf>,
    gt_right: Option<PathBuf>,
    gt_scale: Option<f32>,
}

fn dataset_err(path: &Path, reason: impl Into<String>) -> Error {
    Error::Dataset { path: path.to_path_buf(), reason: reason.into() }
}

fn scene_name(dir: &Path) -> String {
    dir.file_name().map(|n| n.to_string_lossy().to_string()).unwrap_or_else(|| dir.display().to_string())
}

/// Every pair found at `path`, sorted by name.
pub fn discover(path: &Path) -> Result<Vec<PairSpec>> {
    let mut pairs = if path.is_file() {
        from_manifest(path)?
    } else if path.is_dir() {
        let own = from_dir(path);
        if own.is_empty() {
            let mut subdirs: Vec<PathBuf> = std::fs::read_dir(path)
                .map_err(|e| Error::Io { path: path.to_path_buf(), source: e })?
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| p.is_dir())
                .collect();
            subdirs.sort();
            subdirs.iter().flat_map(|d| from_dir(d)).collect()
        } else {
            own
        }
    } else {
        return Err(dataset_err(path, "no such file or directory"));
    };
    if pairs.is_empty() {
        return Err(dataset_err(path, "no stereo pairs found (expected view*.png, left.png/right.png or a manifest)"));
    }
    pairs.sort_by(|a, b| a.name.cmp(&b.name));
    Ok(pairs)
}

/// Only the standard pair of each scene that has ground truth (Middlebury 1-5, Motorcycle).
pub fn with_ground_truth(pairs: Vec<PairSpec>) -> Vec<PairSpec> {
    pairs.into_iter().filter(|p| p.gt_left.is_some()).collect()
}

fn from_dir(dir: &Path) -> Vec<PairSpec> {
    let name = scene_name(dir);
    let views: Vec<usize> = (0..10).filter(|i| dir.join(format!("view{i}.png")).is_file()).collect();
    if views.len() >= 2 {
        let mut out = Vec::new();
        for (a, &i) in views.iter().enumerate() {
            for &j in &views[a + 1..] {
                let gt = |k: usize| {
                    let p = dir.join(format!("disp{k}.png"));
                    p.is_file().then_some(GroundTruth::Png { path: p, scale: 0.5 })
                };
                let standard = (i, j) == (1, 5);
                out.push(PairSpec {
                    name: format!("{name}/view{i}-view{j}"),
                    left: dir.join(format!("view{i}.png")),
                    right: dir.join(format!("view{j}.png")),
                    gt_left: if standard { gt(1) } else { None },
                    gt_right: if standard { gt(5) } else { None },
                });
            }
        }
        return out;
    }
    let (left, right) = (dir.join("left.png"), dir.join("right.png"));
    if left.is_file() && right.is_file() {
        let find = |names: &[&str]| names.iter().map(|n| dir.join(n)).find(|p| p.is_file());
        return vec![PairSpec {
            name,
            left,
            right,
            gt_left: find(&["disp_left.pfm", "disp0.pfm", "disp_left.png"]).map(|p| GroundTruth::from_path(p, 1.0)),
            gt_right: find(&["disp_right.pfm", "disp1.pfm", "disp_right.png"]).map(|p| GroundTruth::from_path(p, 1.0)),
        }];
    }
    Vec::new()
}

fn from_manifest(path: &Path) -> Result<Vec<PairSpec>> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::Io { path: path.to_path_buf(), source: e })?;
    let manifest: Manifest = serde_yaml::from_str(&text).map_err(|e| dataset_err(path, e.to_string()))?;
    let base = path.parent().unwrap_or(Path::new("."));
    Ok(manifest
        .pairs
        .into_iter()
        .enumerate()
        .map(|(i, p)| {
            let scale = p.gt_scale.unwrap_or(1.0);
            PairSpec {
                name: p.name.unwrap_or_else(|| format!("pair{i:03}")),
                left: base.join(p.left),
                right: base.join(p.right),
                gt_left: p.gt_left.map(|g| GroundTruth::from_path(base.join(g), scale)),
                gt_right: p.gt_right.map(|g| GroundTruth::from_path(base.join(g), scale)),
            }
        })
        .collect())
}

impl PairSpec {
    /// Loads the pair, resized by `scale` (images by area averaging, ground truth by nearest sample
    /// with the values scaled: the paper's evaluation convention, `scale` = 2/3 for third size).
    pub fn load(&self, scale: f64) -> Result<StereoSample> {
        let left = load_rgb(&self.left)?;
        let right = load_rgb(&self.right)?;
        if (left.width, left.height) != (right.width, right.height) {
            return Err(dataset_err(
                &self.right,
                format!(
                    "size {}x{} differs from the left view's {}x{}",
                    right.width, right.height, left.width, left.height
                ),
            ));
        }
        let gt_left = self.gt_left.as_ref().map(GroundTruth::load).transpose()?;
        let gt_right = self.gt_right.as_ref().map(GroundTruth::load).transpose()?;
        let mut s = StereoSample { name: self.name.clone(), left, right, gt_left, gt_right };
        if (scale - 1.0).abs() > 1e-9 {
            let w = (s.left.width as f64 * scale).round() as usize;
            let h = (s.left.height as f64 * scale).round() as usize;
            s.left = s.left.resize_area(w, h)?;
            s.right = s.right.resize_area(w, h)?;
            s.gt_left = s.gt_left.map(|g| g.resize_nearest(w, h));
            s.gt_right = s.gt_right.map(|g| g.resize_nearest(w, h));
        }
        Ok(s)
    }
}
