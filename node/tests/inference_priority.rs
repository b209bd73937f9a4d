//! Inference first (`online_learning.inference_priority`): under a flood inference is always
//! behind its input, so a trainer that yields keeps a part of its share; turned off while
//! running, the trainer takes its whole share back. Measured by the pipeline's own budget meter
//! (`train_share_measured`, over the last 30 s: each phase is measured from a fresh meter, the
//! share's change resetting it).

mod live_common;

use sssmnet_node::params::ParamValue;
use sssmnet_node::pipeline::budget::YIELD_FLOOR;
use sssmnet_node::pipeline::live::LiveBackend;
use sssmnet_node::ros::StereoBackend;

use live_common::{diag, flood, flooded_trainer};

fn measured(b: &LiveBackend) -> f64 {
    diag(b, "train_share_measured").parse().unwrap()
}

#[test]
fn under_a_flood_the_trainer_yields_to_inference_and_takes_its_share_back_when_told() {
    let (b, mut k) = flooded_trainer(0.6, true);
    // A new share starts the meter afresh: the yielding phase is measured from here.
    b.on_parameter_changed("online_learning.train_share", &ParamValue::Double(0.61));
    let steps0 = b.trainer_steps();
    flood(&b, &mut k, 12.0);
    let (yielding, yielding_steps) = (measured(&b), b.trainer_steps() - steps0);
    // `/diagnostics` gives the shares to 3 decimals.
    let effective: f64 = diag(&b, "train_share_effective").parse().unwrap();
    let yields: u64 = diag(&b, "trainer_yields").parse().unwrap();
    let superseded = b.superseded();

    b.on_parameter_changed("online_learning.inference_priority", &ParamValue::Bool(false));
    b.on_parameter_changed("online_learning.train_share", &ParamValue::Double(0.6));
    flood(&b, &mut k, 3.0); // the rest that was running ends
    b.on_parameter_changed("online_learning.train_share", &ParamValue::Double(0.61));
    let steps1 = b.trainer_steps();
    flood(&b, &mut k, 12.0);
    let (whole, whole_steps) = (measured(&b), b.trainer_steps() - steps1);
    let effective_off: f64 = diag(&b, "train_share_effective").parse().unwrap();
    let report = format!(
        "yielding: share {yielding:.3} ({yielding_steps} steps, effective {effective:.3}, {yields} yields, \
         {superseded} superseded); priority off: share {whole:.3} ({whole_steps} steps)"
    );
    b.shutdown();
    println!("{report}");
    assert!(superseded > 0 && yields > 0, "{report}");
    assert!(effective <= 0.61 * 0.5 + 1e-3, "the trainer did not yield: {report}");
    assert!(effective >= 0.61 * YIELD_FLOOR - 1e-3, "below the floor: {report}");
    assert!(yielding <= 0.61 * 0.6, "{report}");
    assert!((effective_off - 0.61).abs() < 1e-3, "{report}");
    assert!(whole >= 0.61 * 0.6 && whole >= 1.5 * yielding, "{report}");
    assert!(whole_steps > yielding_steps, "{report}");
}
