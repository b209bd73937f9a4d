//! The DDS participant of the node, from the ROS 2 environment variables, and ros2-client type
//! names of the messages.

use std::net::{IpAddr, Ipv4Addr};

use anyhow::Context as _;
use ros2_client::MessageTypeName;
use rustdds::{DomainParticipant, DomainParticipantBuilder};
use sssmnet_msgs::RosMessage;

/// The DDS participant: `ROS_DOMAIN_ID` (default 0); loopback only when
/// `ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST` (Iron+) or `ROS_LOCALHOST_ONLY=1` (Humble).
pub fn participant() -> anyhow::Result<DomainParticipant> {
    let domain = match std::env::var("ROS_DOMAIN_ID") {
        Ok(s) if !s.trim().is_empty() => s
            .trim()
            .parse::<u16>()
            .ok()
            .filter(|d| *d <= 232)
            .with_context(|| format!("ROS_DOMAIN_ID `{s}` is not a domain id in 0..=232"))?,
        _ => 0,
    };
    let localhost = std::env::var("ROS_AUTOMATIC_DISCOVERY_RANGE").is_ok_and(|v| v == "LOCALHOST")
        || std::env::var("ROS_LOCALHOST_ONLY").is_ok_and(|v| v == "1");
    let mut builder = DomainParticipantBuilder::new(domain);
    if localhost {
        builder = builder.with_only_networks([IpAddr::V4(Ipv4Addr::LOCALHOST)]);
    }
    builder.build().with_context(|| format!("cannot create a DDS participant in domain {domain}"))
}

/// ros2-client's type name from a message's `pkg/msg/Type`.
pub fn type_name<M: RosMessage>() -> MessageTypeName {
    let pkg = M::TYPE_NAME.split('/').next().unwrap_or_default();
    let ty = M::TYPE_NAME.rsplit('/').next().unwrap_or_default();
    MessageTypeName::new(pkg, ty)
}
