//! The node's /diagnostics status: input and output rates over the last period, drops by reason
//! (so users can tell *why* no disparity comes out), and the backend's own
//! key/values.

use sssmnet_msgs::builtin_interfaces::Time;
use sssmnet_msgs::diagnostic_msgs::{DiagnosticArray, DiagnosticStatus, KeyValue};
use sssmnet_msgs::std_msgs::Header;

use crate::drops::DropCounters;
use crate::sync::{SyncPolicy, SyncStats};

/// Cumulative counters at one instant.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Snapshot {
    pub stats: SyncStats,
    pub drops: DropCounters,
    pub outputs: u64,
}

/// Builds the status from the counters at the start (`prev`) and end (`now`) of a period of
/// `period_s` seconds.
pub fn status(
    name: &str,
    policy: SyncPolicy,
    prev: &Snapshot,
    now: &Snapshot,
    period_s: f64,
    backend: Vec<KeyValue>,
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
    let new_drops: Vec<(&str, u64)> = now
        .drops
        .iter()
        .map(|(r, n)| (r.as_str(), n.saturating_sub(prev.drops.get(r))))
        .filter(|(_, n)| *n > 0)
        .collect();
    let pairs = now.stats.pairs.saturating_sub(prev.stats.pairs);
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
    } else {
        (DiagnosticStatus::OK, "ok".to_string())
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
    use crate::drops::DropReason;

    fn value<'a>(s: &'a DiagnosticStatus, k: &str) -> &'a str {
        &s.values.iter().find(|kv| kv.key == k).unwrap().value
    }

    #[test]
    fn rates_drops_and_levels() {
        let prev = Snapshot::default();
        let s = status("sssmnet", SyncPolicy::Exact, &prev, &prev, 1.0, vec![]);
        assert_eq!((s.level, s.message.as_str()), (DiagnosticStatus::OK, "waiting for images"));

        let mut now = Snapshot::default();
        now.stats.left_images = 30;
        now.stats.right_images = 30;
        now.stats.pairs = 28;
        now.outputs = 10;
        now.drops.add(DropReason::NoPartner, 4);
        let s = status("sssmnet", SyncPolicy::Exact, &prev, &now, 2.0, vec![KeyValue::new("model", "fast")]);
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
        let s = status("sssmnet", SyncPolicy::Exact, &now, &later, 1.0, vec![]);
        assert_eq!(s.level, DiagnosticStatus::WARN);
        assert_eq!(s.message, "no synchronized pair yet");
        later.stats.pairs += 30;
        let s = status("sssmnet", SyncPolicy::ApproximateNearest, &now, &later, 1.0, vec![]);
        assert_eq!((s.level, s.message.as_str()), (DiagnosticStatus::OK, "ok"));
    }
}
