//! The pipeline's health as `/diagnostics` reports it: which faults and degradations are ERROR,
//! which WARN, and their messages.

use sssmnet::Model;

#[derive(Debug, Default, Clone, Copy)]
pub(super) struct HealthPrev {
    pub rollbacks: u64,
    pub panics: u64,
    pub errors: u64,
    pub swaps_refused: u64,
    pub non_finite_frames: u64,
}

/// No training step for this long, while frames are being handed to the trainer, is a stall.
pub const TRAINER_STALL_S: f64 = 120.0;
/// More than this share of the pairs of a report period superseded is reported as a warning.
pub const SUPERSEDED_WARN_SHARE: f64 = 0.5;

/// Whether every weight of `model` is finite.
pub fn weights_finite(model: &Model) -> bool {
    tch::no_grad(|| model.vs.variables().values().all(|t| t.isfinite().all().int64_value(&[]) != 0))
}

/// The facts the health of the pipeline is judged on.
#[derive(Debug, Clone, Default)]
pub struct HealthInputs {
    pub online_enabled: bool,
    pub trainer_alive: bool,
    pub shutting_down: bool,
    pub new_panics: u64,
    pub new_errors: u64,
    pub new_rollbacks: u64,
    pub new_swaps_refused: u64,
    pub new_non_finite_frames: u64,
    pub checkpoint_failing: bool,
    pub last_checkpoint_error: String,
    /// Seconds since the last step (or since learning was enabled), with frames waiting for it.
    pub stalled_for_s: Option<f64>,
}

/// Levels as diagnostic_updater users read them: ERROR when something the operator relies on has
/// stopped (online learning dead, adapted weights not being saved), WARN when the pipeline
/// recovered from a fault or runs degraded, nothing when all is well.
pub fn health(h: &HealthInputs) -> Vec<(u8, String)> {
    use sssmnet_msgs::diagnostic_msgs::DiagnosticStatus as D;
    let mut out = Vec::new();
    if h.online_enabled && !h.trainer_alive && !h.shutting_down {
        out.push((D::ERROR, "online learning stopped: the trainer thread ended".to_string()));
    }
    if h.checkpoint_failing {
        out.push((D::ERROR, format!("checkpoint failed: {}", h.last_checkpoint_error)));
    }
    if h.new_panics > 0 {
        out.push((D::WARN, format!("trainer panicked {} time(s) since the last report (step skipped)", h.new_panics)));
    }
    if h.new_errors > 0 {
        out.push((
            D::WARN,
            format!("{} training step(s) or offered frame(s) failed since the last report (see the log)", h.new_errors),
        ));
    }
    if h.new_swaps_refused > 0 {
        out.push((
            D::WARN,
            format!("{} weight swap(s) refused: the trainer's weights were not finite", h.new_swaps_refused),
        ));
    }
    if h.new_rollbacks > 0 {
        out.push((
            D::WARN,
            format!(
                "trainer rolled back {} time(s) since the last report (loss spiked or not finite)",
                h.new_rollbacks
            ),
        ));
    }
    if h.new_non_finite_frames > 0 {
        out.push((
            D::WARN,
            format!(
                "{} frame(s) with non-finite pixels since the last report (not trained on)",
                h.new_non_finite_frames
            ),
        ));
    }
    if let Some(s) = h.stalled_for_s.filter(|s| h.online_enabled && *s >= TRAINER_STALL_S) {
        out.push((D::WARN, format!("online learning enabled but no training step for {s:.0} s")));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use sssmnet_msgs::diagnostic_msgs::DiagnosticStatus as D;

    fn healthy() -> HealthInputs {
        HealthInputs { online_enabled: true, trainer_alive: true, ..Default::default() }
    }

    #[test]
    fn health_levels_and_messages() {
        assert!(health(&healthy()).is_empty());
        let stalled = HealthInputs { stalled_for_s: Some(TRAINER_STALL_S + 5.0), ..healthy() };
        assert_eq!(health(&stalled), vec![(D::WARN, "online learning enabled but no training step for 125 s".into())]);
        // Not a stall while learning is off, or before the threshold.
        assert!(health(&HealthInputs { online_enabled: false, ..stalled.clone() }).is_empty());
        assert!(health(&HealthInputs { stalled_for_s: Some(10.0), ..healthy() }).is_empty());
        let dead = HealthInputs { trainer_alive: false, ..healthy() };
        assert_eq!(health(&dead)[0], (D::ERROR, "online learning stopped: the trainer thread ended".into()));
        assert!(health(&HealthInputs { shutting_down: true, ..dead }).is_empty());
        let failing = HealthInputs {
            checkpoint_failing: true,
            last_checkpoint_error: "/x: No space left on device".into(),
            new_panics: 2,
            new_errors: 1,
            ..healthy()
        };
        assert_eq!(
            health(&failing),
            vec![
                (D::ERROR, "checkpoint failed: /x: No space left on device".into()),
                (D::WARN, "trainer panicked 2 time(s) since the last report (step skipped)".into()),
                (D::WARN, "1 training step(s) or offered frame(s) failed since the last report (see the log)".into()),
            ]
        );
    }
}
