//! Accuracy reporting of a replay against the bag's ground truth: per-frame and mean metrics,
//! CSV and JSON files, colourised disparity and error PNGs of a few frames, and a plot of error
//! and loss against frames.

use std::collections::HashMap;
use std::io::Write;
use std::path::Path;

use anyhow::{Context, Result};
use image::{Rgb, RgbImage as Png};
use serde::Serialize;
use serde_json::json;
use sssmnet::image_io::DisparityMap;
use sssmnet::metrics::{self, Evaluation};

use super::{ReplayOptions, ReplayOutcome};

#[derive(Debug, Clone, Serialize)]
pub struct FrameRecord {
    pub index: usize,
    pub stamp_ns: i64,
    pub width: usize,
    pub height: usize,
    pub train_steps: u64,
    /// Mean training loss of the steps run for this frame (NaN when none).
    pub loss: f64,
    pub infer_ms: f64,
    pub train_ms: f64,
    pub metrics: Option<Evaluation>,
    /// `--realtime`: seconds from the start of the replay to this output.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub wall_s: Option<f64>,
}

/// Mean non-occluded and all-pixel metrics of the frames that have ground truth.
pub fn mean(frames: &[FrameRecord]) -> Option<Evaluation> {
    let evals: Vec<Evaluation> = frames.iter().filter_map(|f| f.metrics).collect();
    if evals.is_empty() {
        return None;
    }
    let noc: Vec<_> = evals.iter().map(|e| e.noc).collect();
    let all: Vec<_> = evals.iter().map(|e| e.all).collect();
    Some(Evaluation { noc: metrics::mean(&noc), all: metrics::mean(&all) })
}

pub fn write_csv(path: &Path, frames: &[FrameRecord]) -> Result<()> {
    let mut f = std::fs::File::create(path).with_context(|| format!("creating {}", path.display()))?;
    writeln!(f, "frame,stamp_ns,width,height,train_steps,loss,infer_ms,train_ms,noc_bad_0_5,noc_bad_1,noc_bad_2,noc_bad_3,noc_epe,noc_d1,all_bad_1,all_bad_3,all_epe")?;
    for r in frames {
        let m = r.metrics.map(|e| {
            format!(
                "{:.4},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4}",
                e.noc.bad_0_5,
                e.noc.bad_1,
                e.noc.bad_2,
                e.noc.bad_3,
                e.noc.epe,
                e.noc.d1,
                e.all.bad_1,
                e.all.bad_3,
                e.all.epe
            )
        });
        writeln!(
            f,
            "{},{},{},{},{},{:.6},{:.2},{:.2},{}",
            r.index,
            r.stamp_ns,
            r.width,
            r.height,
            r.train_steps,
            r.loss,
            r.infer_ms,
            r.train_ms,
            m.unwrap_or_else(|| ",,,,,,,,".into())
        )?;
    }
    Ok(())
}

/// A perceptual colour ramp (blue -> cyan -> yellow -> red) for t in [0, 1].
fn ramp(t: f32) -> Rgb<u8> {
    let t = t.clamp(0.0, 1.0);
    let stops = [
        (0.0, [48, 18, 59]),
        (0.25, [40, 150, 230]),
        (0.5, [60, 220, 120]),
        (0.75, [250, 200, 40]),
        (1.0, [180, 20, 10]),
    ];
    for w in stops.windows(2) {
        let ((t0, c0), (t1, c1)) = (w[0], w[1]);
        if t <= t1 {
            let a = (t - t0) / (t1 - t0);
            let mix = |i: usize| (c0[i] as f32 + a * (c1[i] as f32 - c0[i] as f32)) as u8;
            return Rgb([mix(0), mix(1), mix(2)]);
        }
    }
    Rgb([180, 20, 10])
}

/// Disparity PNG coloured over [0, max]; unknown pixels black.
pub fn disparity_png(map: &DisparityMap, max: f32, path: &Path) -> Result<()> {
    let mut img = Png::new(map.width as u32, map.height as u32);
    for (i, px) in img.pixels_mut().enumerate() {
        let d = map.data[i];
        *px = if d.is_finite() { ramp(d / max.max(1e-3)) } else { Rgb([0, 0, 0]) };
    }
    img.save(path).with_context(|| format!("writing {}", path.display()))
}

/// Error map: |d - gt| coloured over [0, 3] px (red = more than 3 px); black where no ground truth.
pub fn error_png(pred: &DisparityMap, gt: &DisparityMap, path: &Path) -> Result<()> {
    let mut img = Png::new(gt.width as u32, gt.height as u32);
    for (i, px) in img.pixels_mut().enumerate() {
        let (p, g) = (pred.data.get(i).copied().unwrap_or(f32::NAN), gt.data[i]);
        *px = if !g.is_finite() {
            Rgb([0, 0, 0])
        } else if !p.is_finite() {
            Rgb([255, 255, 255])
        } else {
            ramp((p - g).abs() / 3.0)
        };
    }
    img.save(path).with_context(|| format!("writing {}", path.display()))
}

/// A line plot of series against the frame index, each scaled to its own range (legend in the
/// file name and the JSON report; the first series is red, the second blue).
pub fn plot_png(series: &[(&str, Vec<f64>)], path: &Path) -> Result<()> {
    let (w, h, m) = (640u32, 320u32, 20u32);
    let mut img = Png::from_pixel(w, h, Rgb([255, 255, 255]));
    for x in m..w - m {
        img.put_pixel(x, h - m, Rgb([0, 0, 0]));
    }
    for y in m..h - m {
        img.put_pixel(m, y, Rgb([0, 0, 0]));
    }
    let colours = [Rgb([200, 30, 30]), Rgb([30, 60, 200]), Rgb([30, 150, 30])];
    for (k, (_, ys)) in series.iter().enumerate() {
        let finite: Vec<(usize, f64)> = ys.iter().copied().enumerate().filter(|(_, y)| y.is_finite()).collect();
        if finite.len() < 2 {
            continue;
        }
        let (lo, hi) = finite.iter().fold((f64::MAX, f64::MIN), |(a, b), &(_, y)| (a.min(y), b.max(y)));
        let span = (hi - lo).max(1e-12);
        let n = ys.len().max(2) - 1;
        let to_px = |i: usize, y: f64| {
            let x = m as f64 + (w - 2 * m) as f64 * i as f64 / n as f64;
            let yy = (h - m) as f64 - (h - 2 * m) as f64 * (y - lo) / span;
            (x, yy)
        };
        for pair in finite.windows(2) {
            let (x0, y0) = to_px(pair[0].0, pair[0].1);
            let (x1, y1) = to_px(pair[1].0, pair[1].1);
            let steps = ((x1 - x0).abs().max((y1 - y0).abs()) as usize).max(1);
            for s in 0..=steps {
                let t = s as f64 / steps as f64;
                let (x, y) = ((x0 + t * (x1 - x0)) as u32, (y0 + t * (y1 - y0)) as u32);
                if x < w && y < h {
                    img.put_pixel(x, y, colours[k % colours.len()]);
                }
            }
        }
    }
    img.save(path).with_context(|| format!("writing {}", path.display()))
}

/// The log line of a frame with ground truth (non-occluded metrics).
pub fn frame_line(r: &FrameRecord) -> Option<String> {
    let n = r.metrics?.noc;
    let training =
        if r.train_steps > 0 { format!(", after {} steps, loss {:.4}", r.train_steps, r.loss) } else { String::new() };
    Some(format!(
        "frame {:4} stamp {} {}x{}: bad-0.5 {:6.2} bad-1 {:6.2} bad-2 {:6.2} bad-3 {:6.2} EPE {:6.3} D1 {:6.2} (non-occluded){training}",
        r.index, r.stamp_ns, r.width, r.height, n.bad_0_5, n.bad_1, n.bad_2, n.bad_3, n.epe, n.d1
    ))
}

/// The summary JSON (`--summary`) and the report folder (`--report`): CSV, JSON and the plot.
pub fn write_reports(opts: &ReplayOptions, o: &ReplayOutcome) -> Result<()> {
    let mean = mean(&o.frames);
    let n = o.frames.len().max(1) as f64;
    let summary = json!({
        "bag": opts.bag, "out": opts.out,
        "frames_in": o.frames_in, "frames_out": o.frames_out,
        "pairs_dropped": o.drops.iter().filter(|(_, n)| *n > 0).map(|(r, n)| (r.as_str(), n)).collect::<HashMap<_, _>>(),
        "damage": o.damage,
        "adapt_steps": opts.adapt_steps,
        "trainer_ms": opts.trainer_costs.map(|c| json!({"step": c.step_ms, "admission": c.admission_ms})),
        "trainer_steps": o.frames.iter().map(|f| f.train_steps).sum::<u64>(),
        "online_learning": opts.settings.online_enabled,
        "mean": mean,
        "mean_infer_ms": o.frames.iter().map(|f| f.infer_ms).sum::<f64>() / n,
        "mean_train_ms": o.frames.iter().map(|f| f.train_ms).sum::<f64>() / n,
        "mean_frame_ms": o.frames.iter().map(|f| f.infer_ms + f.train_ms).sum::<f64>() / n,
        "realtime": o.realtime,
        "virtual_trainer": o.virtual_trainer,
    });
    if let Some(path) = &opts.summary {
        write_json(path, &summary)?;
    }
    if let Some(dir) = &opts.report_dir {
        write_csv(&dir.join("frames.csv"), &o.frames)?;
        write_json(&dir.join("frames.json"), &json!({"summary": summary, "frames": o.frames}))?;
        let bad1: Vec<f64> = o.frames.iter().map(|f| f.metrics.map_or(f64::NAN, |e| e.noc.bad_1)).collect();
        let loss: Vec<f64> = o.frames.iter().map(|f| f.loss).collect();
        plot_png(&[("bad-1 (red)", bad1), ("loss (blue)", loss)], &dir.join("error_and_loss_vs_frame.png"))?;
    }
    Ok(())
}

fn write_json(path: &Path, value: &serde_json::Value) -> Result<()> {
    std::fs::write(path, serde_json::to_string_pretty(value)?).with_context(|| format!("writing {}", path.display()))
}
