//! The node's /diagnostics status: input and output rates over the last period, drops by reason
//! (so users can tell *why* no disparity comes out), and the backend's own
//! key/values.

use sssmnet_msgs::builtin_interfaces::Time;
use sssmnet_msgs::diagnostic_msgs::{DiagnosticArray, DiagnosticStatus, KeyValue};
use sssmnet_msgs::std_msgs::Header;

use crate::drops::{DropCounters, DropReason};
use crate::pipeline::live::SUPERSEDED_WARN_SHARE;
use crate::sync::{SyncPolicy, SyncStats};

/// Cumulative counters at one instant.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Snapshot {
    pub stats: SyncStats,
    pub drops: DropCounters,
    pub outputs: u64,
}

/// Pairs of the period superseded in the hand-off to inference (drops count 2 images a pair).
fn superseded_pairs(prev: &Snapshot, now: &Snapshot) -> u64 {
    now.drops.get(DropReason::Superseded).saturating_sub(prev.drops.get(DropReason::Superseded)) / 2
}

/// Builds the status from the counters at the start (`prev`) and end (`now`) of a period of
/// `period_s` seconds, with the backend's values and health: the level is the worst of the input
/// side's and the backend's, and the message lists every problem, worst first.
pub fn status(
    name: &str,
    policy: SyncPolicy,
    prev: &Snapshot,
    now: &Snapshot,
    period_s: f64,
    backend: Vec<KeyValue>,
    health: Vec<(u8, String)>,
) -> DiagnosticStatus {
    let rate = |a: u64, b: u64| {
        if period_s > 0.0 {
            b.saturating_sub(a) as f64 / period_s
        } else {
            0.0
        }
    };
    let images_in = (now.stats.left_images + now.stats.right_images)
        .saturating_sub(prev.stats.left_images + prev.stats.right_images);
    // Superseded pairs are the design (newest pair wins) unless most pairs are: judged below.
    let new_drops: Vec<(&str, u64)> = now
        .drops
        .iter()
        .filter(|(r, _)| *r != DropReason::Superseded)
        .map(|(r, n)| (r.as_str(), n.saturating_sub(prev.drops.get(r))))
        .filter(|(_, n)| *n > 0)
        .collect();
    let pairs = now.stats.pairs.saturating_sub(prev.stats.pairs);
    let superseded = superseded_pairs(prev, now);
    let (level, message) = if images_in == 0 {
        (DiagnosticStatus::OK, "waiting for images".to_string())
    } else if pairs == 0 {
        let why = if new_drops.is_empty() {
            "no synchronized pair yet".to_string()
        } else {
            format!("no synchronized pair: dropping ({})", list(&new_drops))
        };
        (DiagnosticStatus::WARN, why)
    } else if !new_drops.is_empty() {
        (DiagnosticStatus::WARN, format!("dropping inputs ({})", list(&new_drops)))
    } else if superseded as f64 > SUPERSEDED_WARN_SHARE * pairs as f64 {
        (
            DiagnosticStatus::WARN,
            format!(
                "inference keeps up with {} of {pairs} pairs: {superseded} superseded by newer ones (input faster than inference)",
                pairs.saturating_sub(superseded)
            ),
        )
    } else {
        (DiagnosticStatus::OK, "ok".to_string())
    };
    // The backend's problems, worst first, before the input side's; the level is the worst.
    let mut health = health;
    health.sort_by_key(|(l, _)| std::cmp::Reverse(*l));
    let (level, message) = match health.first() {
        Some(&(worst, _)) => {
            let mut parts: Vec<String> = health.into_iter().map(|(_, m)| m).collect();
            if level != DiagnosticStatus::OK {
                parts.push(message);
            }
            (worst.max(level), parts.join("; "))
        }
        None => (level, message),
    };
    let policy = match policy {
        SyncPolicy::Exact => "exact".to_string(),
        SyncPolicy::ApproximateEpsilon { tolerance_ns } => {
            format!("approximate (tolerance {} s)", tolerance_ns as f64 * 1e-9)
        }
        SyncPolicy::ApproximateNearest => "approximate (nearest)".to_string(),
    };
    let mut values = vec![
        KeyValue::new("sync_policy", policy),
        KeyValue::new("input_pair_rate_hz", format!("{:.2}", rate(prev.stats.pairs, now.stats.pairs))),
        KeyValue::new("left_image_rate_hz", format!("{:.2}", rate(prev.stats.left_images, now.stats.left_images))),
        KeyValue::new("right_image_rate_hz", format!("{:.2}", rate(prev.stats.right_images, now.stats.right_images))),
        KeyValue::new("output_rate_hz", format!("{:.2}", rate(prev.outputs, now.outputs))),
        KeyValue::new("pairs_total", now.stats.pairs.to_string()),
        KeyValue::new("outputs_total", now.outputs.to_string()),
        KeyValue::new("drops_total", now.drops.total().to_string()),
    ];
    values.extend(now.drops.iter().map(|(r, n)| KeyValue::new(format!("drops_{}", r.as_str()), n.to_string())));
    values.extend(backend);
    DiagnosticStatus { level, name: format!("{name}: stereo depth"), message, hardware_id: String::new(), values }
}

fn list(drops: &[(&str, u64)]) -> String {
    drops.iter().map(|(r, n)| format!("{r}: {n}")).collect::<Vec<_>>().join(", ")
}

pub fn array(stamp: Time, status: DiagnosticStatus) -> DiagnosticArray {
    DiagnosticArray { header: Header { stamp, frame_id: String::new() }, status: vec![status] }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn value<'a>(s: &'a DiagnosticStatus, k: &str) -> &'a str {
        &s.values.iter().find(|kv| kv.key == k).unwrap().value
    }

    #[test]
    fn rates_drops_and_levels() {
        let prev = Snapshot::default();
        let s = status("sssmnet", SyncPolicy::Exact, &prev, &prev, 1.0, vec![], vec![]);
        assert_eq!((s.level, s.message.as_str()), (DiagnosticStatus::OK, "waiting for images"));

        let mut now = Snapshot::default();
        now.stats.left_images = 30;
        now.stats.right_images = 30;
        now.stats.pairs = 28;
        now.outputs = 10;
        now.drops.add(DropReason::NoPartner, 4);
        let s = status("sssmnet", SyncPolicy::Exact, &prev, &now, 2.0, vec![KeyValue::new("model", "fast")], vec![]);
        assert_eq!(s.level, DiagnosticStatus::WARN);
        assert!(s.message.contains("no_partner: 4"), "{}", s.message);
        assert_eq!(value(&s, "input_pair_rate_hz"), "14.00");
        assert_eq!(value(&s, "output_rate_hz"), "5.00");
        assert_eq!(value(&s, "drops_no_partner"), "4");
        assert_eq!(value(&s, "drops_total"), "4");
        assert_eq!(value(&s, "model"), "fast");
        assert_eq!(s.name, "sssmnet: stereo depth");

        let mut later = now;
        later.stats.left_images += 30;
        later.stats.right_images += 30;
        let s = status("sssmnet", SyncPolicy::Exact, &now, &later, 1.0, vec![], vec![]);
        assert_eq!(s.level, DiagnosticStatus::WARN);
        assert_eq!(s.message, "no synchronized pair yet");
        later.stats.pairs += 30;
        let s = status("sssmnet", SyncPolicy::ApproximateNearest, &now, &later, 1.0, vec![], vec![]);
        assert_eq!((s.level, s.message.as_str()), (DiagnosticStatus::OK, "ok"));
    }

    /// A report period in which `pairs` synchronized pairs arrived.
    fn period(pairs: u64) -> (Snapshot, Snapshot) {
        let mut prev = Snapshot::default();
        prev.stats.left_images = 1;
        let mut now = prev;
        now.stats.left_images += pairs;
        now.stats.right_images += pairs;
        now.stats.pairs += pairs;
        (prev, now)
    }

    #[test]
    fn superseded_pairs_warn_only_at_a_high_share() {
        let (prev, mut now) = period(60);
        now.drops.add(DropReason::Superseded, 2 * 20); // a third of the pairs: by design
        let s = status("sssmnet", SyncPolicy::Exact, &prev, &now, 2.0, vec![], vec![]);
        assert_eq!((s.level, s.message.as_str()), (DiagnosticStatus::OK, "ok"));
        assert_eq!(value(&s, "drops_superseded"), "40");
        now.drops.add(DropReason::Superseded, 2 * 30); // 50 of 60
        let s = status("sssmnet", SyncPolicy::Exact, &prev, &now, 2.0, vec![], vec![]);
        assert_eq!(s.level, DiagnosticStatus::WARN);
        assert!(s.message.contains("keeps up with 10 of 60 pairs: 50 superseded"), "{}", s.message);
    }

    #[test]
    fn backend_health_sets_the_level_and_says_what_happened() {
        let (prev, now) = period(30);
        let health = vec![
            (DiagnosticStatus::WARN, "trainer panicked 1 time(s)".to_string()),
            (DiagnosticStatus::ERROR, "checkpoint failed: read-only".to_string()),
        ];
        let s = status("sssmnet", SyncPolicy::Exact, &prev, &now, 1.0, vec![], health);
        assert_eq!(s.level, DiagnosticStatus::ERROR);
        assert_eq!(s.message, "checkpoint failed: read-only; trainer panicked 1 time(s)");
        let s = status("sssmnet", SyncPolicy::Exact, &prev, &now, 1.0, vec![], vec![]);
        assert_eq!((s.level, s.message.as_str()), (DiagnosticStatus::OK, "ok"));
    }
}
