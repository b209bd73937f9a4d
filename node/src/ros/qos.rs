//! QoS profiles from the `qos.*` parameters: subscriptions default to SensorDataQoS (best effort,
//! keep last 5, volatile; REP-2003 consumers), publishers to reliable keep-last 1 like
//! stereo_image_proc's `disparity`. Services use rmw's services default.

use ros2_client::qos::{Durability, History, Reliability, WhenFull};
use ros2_client::QosProfile;

use crate::params::{ParamError, ParamStore};

fn reliability(name: &str) -> Reliability {
    if name == "reliable" {
        Reliability::Reliable { when_full: WhenFull::DEFAULT }
    } else {
        Reliability::BestEffort
    }
}

fn depth(store: &ParamStore, name: &str) -> Result<usize, ParamError> {
    // The declared range is [1, 1000], so the conversion cannot fail for a validated store.
    Ok(usize::try_from(store.get_i64(name)?.max(1)).unwrap_or(1))
}

/// Image and camera_info subscriptions.
pub fn subscription(store: &ParamStore) -> Result<QosProfile, ParamError> {
    Ok(QosProfile::subscription_default()
        .reliability(reliability(store.get_str("qos.subscription.reliability")?))
        .durability(Durability::Volatile)
        .history(History::KeepLast { depth: depth(store, "qos.subscription.depth")? }))
}

/// `disparity`, `depth`, `confidence`.
pub fn publisher(store: &ParamStore) -> Result<QosProfile, ParamError> {
    let durability = match store.get_str("qos.publisher.durability")? {
        "transient_local" => Durability::TransientLocal,
        _ => Durability::Volatile,
    };
    Ok(QosProfile::publisher_default()
        .reliability(reliability(store.get_str("qos.publisher.reliability")?))
        .durability(durability)
        .history(History::KeepLast { depth: depth(store, "qos.publisher.depth")? }))
}

/// rmw_qos_profile_services_default: reliable, volatile, keep last 10.
pub fn services() -> QosProfile {
    QosProfile::publisher_default()
        .reliability(Reliability::Reliable { when_full: WhenFull::DEFAULT })
        .durability(Durability::Volatile)
        .history(History::KeepLast { depth: 10 })
}

/// /diagnostics and /parameter_events: reliable, keep last 10 (rclcpp's defaults for both).
pub fn events() -> QosProfile {
    services()
}

/// /clock as rclcpp's TimeSource subscribes it (ClockQoS): best effort, keep last 1.
pub fn clock() -> QosProfile {
    QosProfile::subscription_default().history(History::KeepLast { depth: 1 })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::params::ParamValue;

    #[test]
    fn defaults_and_overrides() {
        let mut s = ParamStore::new();
        let sub = subscription(&s).unwrap();
        assert_eq!(sub.reliability, Reliability::BestEffort);
        assert_eq!(sub.history, History::KeepLast { depth: 5 });
        let p = publisher(&s).unwrap();
        assert!(matches!(p.reliability, Reliability::Reliable { .. }));
        assert_eq!(p.history, History::KeepLast { depth: 1 });
        assert_eq!(p.durability, Durability::Volatile);
        s.apply_overrides(&[
            ("qos.subscription.reliability".into(), ParamValue::String("reliable".into())),
            ("qos.publisher.durability".into(), ParamValue::String("transient_local".into())),
            ("qos.publisher.depth".into(), ParamValue::Integer(3)),
        ])
        .unwrap();
        assert!(matches!(subscription(&s).unwrap().reliability, Reliability::Reliable { .. }));
        let p = publisher(&s).unwrap();
        assert_eq!(p.durability, Durability::TransientLocal);
        assert_eq!(p.history, History::KeepLast { depth: 3 });
    }
}
