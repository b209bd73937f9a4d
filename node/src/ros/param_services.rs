//! The six rcl_interfaces parameter services (`~/list_parameters`, `~/get_parameters`,
//! `~/get_parameter_types`, `~/set_parameters`, `~/set_parameters_atomically`,
//! `~/describe_parameters`) on raw RustDDS endpoints, so that one server answers callers using
//! either service layout (see [`super::rpc`]).
//!
//! Semantics follow rclcpp's ParameterService: get/describe with an undeclared name answer an
//! empty list, get_parameter_types answers NOT_SET for it; set_parameters validates and applies
//! each parameter on its own, set_parameters_atomically all or none. Accepted changes are
//! returned to the caller (post-set), which publishes /parameter_events and informs the backend.
//!
//! Replies to a client whose reply reader we have not discovered yet would be lost (volatile
//! writer), so such replies wait (up to [`REPLY_MATCH_TIMEOUT`]) until the reader matches.
//!
//! The endpoints are announced as the node's in `ros_discovery_info` (ros2-client lists only what
//! its Node API created), so that `ros2 service list` and `ros2 node info` show the services.

use std::cell::RefCell;
use std::collections::BTreeSet;
use std::time::{Duration, Instant};

use ros2_client::parameters::raw;
use ros2_client::rcl_interfaces as rcl;
use ros2_client::{Gid, Node};
use rustdds::no_key::{DataWriter, DeserializedCacheChange, SimpleDataReader};
use rustdds::{
    DataWriterStatus, DomainParticipant, QosPolicies, RTPSEntity, StatusEvented, Timestamp, TopicKind,
    WriteOptionsBuilder, GUID,
};
use serde::Serialize;

use super::param_convert::{descriptor_to_raw, from_raw, to_raw};
use super::rpc::{self, IncomingRequest, RawAdapter, RawReply, RawSample, ReplyTo, RpcError};
use crate::params::{ParamStore, ParamType, ParamValue, SetResult};

pub const REPLY_MATCH_TIMEOUT: Duration = Duration::from_secs(1);

#[derive(Debug, thiserror::Error)]
pub enum ServiceError {
    #[error("cannot create parameter service endpoints: {0}")]
    Create(String),
    #[error("{service}: {source}")]
    Request {
        service: &'static str,
        #[source]
        source: RpcError,
    },
    #[error("{service}: cannot send reply: {detail}")]
    Reply { service: &'static str, detail: String },
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ServiceKind {
    ListParameters,
    GetParameters,
    GetParameterTypes,
    SetParameters,
    SetParametersAtomically,
    DescribeParameters,
}

impl ServiceKind {
    pub const ALL: [ServiceKind; 6] = [
        ServiceKind::ListParameters,
        ServiceKind::GetParameters,
        ServiceKind::GetParameterTypes,
        ServiceKind::SetParameters,
        ServiceKind::SetParametersAtomically,
        ServiceKind::DescribeParameters,
    ];

    /// Name under the node (`~/<name>`).
    pub fn service_name(self) -> &'static str {
        match self {
            ServiceKind::ListParameters => "list_parameters",
            ServiceKind::GetParameters => "get_parameters",
            ServiceKind::GetParameterTypes => "get_parameter_types",
            ServiceKind::SetParameters => "set_parameters",
            ServiceKind::SetParametersAtomically => "set_parameters_atomically",
            ServiceKind::DescribeParameters => "describe_parameters",
        }
    }

    /// rcl_interfaces service type.
    pub fn type_name(self) -> &'static str {
        match self {
            ServiceKind::ListParameters => "ListParameters",
            ServiceKind::GetParameters => "GetParameters",
            ServiceKind::GetParameterTypes => "GetParameterTypes",
            ServiceKind::SetParameters => "SetParameters",
            ServiceKind::SetParametersAtomically => "SetParametersAtomically",
            ServiceKind::DescribeParameters => "DescribeParameters",
        }
    }
}

/// One service: the request reader and reply writer.
pub struct Endpoint {
    pub kind: ServiceKind,
    pub reader: SimpleDataReader<RawSample, RawAdapter<RawSample>>,
    writer: DataWriter<RawReply, RawAdapter<RawReply>>,
    /// Remote readers matched to `writer` (from its PublicationMatched statuses).
    matched: RefCell<BTreeSet<GUID>>,
}

struct PendingReply {
    endpoint: usize,
    client_prefix: [u8; 12],
    reply: RawReply,
    to: ReplyTo,
    deadline: Instant,
}

/// The parameter services of one node.
pub struct ParamServices {
    pub endpoints: Vec<Endpoint>,
    pending: RefCell<Vec<PendingReply>>,
    // Keep the DDS publisher/subscriber alive as long as the endpoints.
    _publisher: rustdds::Publisher,
    _subscriber: rustdds::Subscriber,
}

fn prefix_of(guid: &GUID) -> [u8; 12] {
    let b = guid.to_bytes();
    let mut p = [0; 12];
    p.copy_from_slice(&b[..12]);
    p
}

impl ParamServices {
    /// Creates the endpoints `rq/<fqn>/<service>Request` and `rr/<fqn>/<service>Reply` on `dp` (the
    /// participant of `node`) and announces them as `node`'s.
    pub fn new(
        node: &mut Node,
        dp: &DomainParticipant,
        node_fqn: &str,
        qos: &QosPolicies,
    ) -> Result<Self, ServiceError> {
        let err = |e: &dyn std::fmt::Display| ServiceError::Create(e.to_string());
        let publisher = dp.create_publisher(qos).map_err(|e| err(&e))?;
        let subscriber = dp.create_subscriber(qos).map_err(|e| err(&e))?;
        let mut endpoints = Vec::new();
        for kind in ServiceKind::ALL {
            let base = format!("{node_fqn}/{}", kind.service_name());
            let ty = kind.type_name();
            let topic = |name: String, type_name: String| {
                dp.create_topic(name, type_name, qos, TopicKind::NoKey).map_err(|e| err(&e))
            };
            let rq = topic(format!("rq{base}Request"), format!("rcl_interfaces::srv::dds_::{ty}_Request_"))?;
            let rr = topic(format!("rr{base}Reply"), format!("rcl_interfaces::srv::dds_::{ty}_Response_"))?;
            let reader = subscriber
                .create_simple_datareader_no_key::<RawSample, RawAdapter<RawSample>>(&rq, None)
                .map_err(|e| err(&e))?;
            let writer =
                publisher.create_datawriter_no_key::<RawReply, RawAdapter<RawReply>>(&rr, None).map_err(|e| err(&e))?;
            endpoints.push(Endpoint { kind, reader, writer, matched: RefCell::new(BTreeSet::new()) });
        }
        node.announce_endpoints(
            endpoints.iter().map(|e| Gid::from(e.reader.guid())),
            endpoints.iter().map(|e| Gid::from(e.writer.guid())),
        );
        Ok(ParamServices {
            endpoints,
            pending: RefCell::new(Vec::new()),
            _publisher: publisher,
            _subscriber: subscriber,
        })
    }

    /// Answers one request of endpoint `index`. Returns the accepted changes, one group per
    /// /parameter_events message (rclcpp publishes one event per parameter for SetParameters and
    /// one for a whole SetParametersAtomically).
    pub fn handle(
        &self,
        index: usize,
        sample: DeserializedCacheChange<RawSample>,
        store: &mut ParamStore,
    ) -> Result<Vec<Vec<(String, ParamValue)>>, ServiceError> {
        let Some(ep) = self.endpoints.get(index) else {
            return Ok(Vec::new());
        };
        let service = ep.kind.service_name();
        let req = IncomingRequest {
            body: &sample.sample.body,
            encoding: sample.sample.encoding,
            writer_guid: sample.writer_guid,
            sequence_number: sample.sequence_number,
            related: sample.write_options.related_sample_identity(),
        };
        let bad = |source| ServiceError::Request { service, source };
        let mut events = Vec::new();
        let (reply, to) = match ep.kind {
            ServiceKind::ListParameters => {
                let (r, to) = rpc::decode_request::<rcl::ListParametersRequest>(&req).map_err(bad)?;
                let (names, prefixes) = store.list(&r.prefixes, r.depth);
                let resp = rcl::ListParametersResponse { result: rcl::ListParametersResult { names, prefixes } };
                (encode(&resp, &to, service)?, to)
            }
            ServiceKind::GetParameters => {
                let (r, to) = rpc::decode_request::<rcl::GetParametersRequest>(&req).map_err(bad)?;
                let values: Option<Vec<_>> = r.names.iter().map(|n| store.get(n).map(to_raw)).collect();
                let resp = rcl::GetParametersResponse { values: values.unwrap_or_default() };
                (encode(&resp, &to, service)?, to)
            }
            ServiceKind::GetParameterTypes => {
                let (r, to) = rpc::decode_request::<rcl::GetParameterTypesRequest>(&req).map_err(bad)?;
                let values = r
                    .names
                    .iter()
                    .map(|n| store.get(n).map_or(ParamType::NotSet, ParamValue::param_type) as u8)
                    .collect();
                (encode(&rcl::GetParameterTypesResponse { values }, &to, service)?, to)
            }
            ServiceKind::SetParameters => {
                let (r, to) = rpc::decode_request::<rcl::SetParametersRequest>(&req).map_err(bad)?;
                let mut results = Vec::with_capacity(r.parameter.len());
                for p in &r.parameter {
                    let result = match from_raw(&p.value) {
                        Ok(v) => {
                            let res = store.validate_and_set(&[(p.name.clone(), v)]).remove(0);
                            if res.successful {
                                if let Some(v) = store.get(&p.name) {
                                    events.push(vec![(p.name.clone(), v.clone())]);
                                }
                            }
                            res
                        }
                        Err(reason) => SetResult::refused(reason),
                    };
                    results.push(raw::SetParametersResult { successful: result.successful, reason: result.reason });
                }
                (encode(&rcl::SetParametersResponse { results }, &to, service)?, to)
            }
            ServiceKind::SetParametersAtomically => {
                let (r, to) = rpc::decode_request::<rcl::SetParametersRequest>(&req).map_err(bad)?;
                let changes: Result<Vec<_>, String> =
                    r.parameter.iter().map(|p| from_raw(&p.value).map(|v| (p.name.clone(), v))).collect();
                let result = match changes {
                    Ok(changes) => {
                        let res = store.set_atomically(&changes);
                        if res.successful {
                            events.push(
                                changes
                                    .iter()
                                    .filter_map(|(n, _)| store.get(n).map(|v| (n.clone(), v.clone())))
                                    .collect(),
                            );
                        }
                        res
                    }
                    Err(reason) => SetResult::refused(reason),
                };
                let resp = rcl::SetParametersAtomicallyResponse {
                    result: raw::SetParametersResult { successful: result.successful, reason: result.reason },
                };
                (encode(&resp, &to, service)?, to)
            }
            ServiceKind::DescribeParameters => {
                let (r, to) = rpc::decode_request::<rcl::DescribeParametersRequest>(&req).map_err(bad)?;
                let values: Option<Vec<_>> =
                    r.names.iter().map(|n| store.descriptor(n).map(descriptor_to_raw)).collect();
                let resp = rcl::DescribeParametersResponse { values: values.unwrap_or_default() };
                (encode(&resp, &to, service)?, to)
            }
        };
        let client_prefix = match to.related_sample_identity() {
            Some(rel) => prefix_of(&rel.writer_guid),
            None => prefix_of(&req.writer_guid),
        };
        self.pending.borrow_mut().push(PendingReply {
            endpoint: index,
            client_prefix,
            reply,
            to,
            deadline: Instant::now() + REPLY_MATCH_TIMEOUT,
        });
        self.flush_replies();
        Ok(events)
    }

    /// Sends the replies whose client reader has matched (or whose wait timed out). Call often.
    pub fn flush_replies(&self) {
        let mut pending = self.pending.borrow_mut();
        if pending.is_empty() {
            return;
        }
        let now = Instant::now();
        pending.retain(|p| {
            let Some(ep) = self.endpoints.get(p.endpoint) else { return false };
            ep.refresh_matches();
            let matched = ep.matched.borrow().iter().any(|g| prefix_of(g) == p.client_prefix);
            if !matched && now < p.deadline {
                return true;
            }
            if !matched {
                log::warn!(
                    "{}: the client's reply reader did not match within {:?}; replying anyway",
                    ep.kind.service_name(),
                    REPLY_MATCH_TIMEOUT
                );
            }
            let opts = WriteOptionsBuilder::new()
                .source_timestamp(Timestamp::now())
                .related_sample_identity_opt(p.to.related_sample_identity())
                .build();
            if let Err(e) = ep.writer.write_with_options(p.reply.clone(), opts) {
                log::warn!("{}: cannot send reply: {e:?}", ep.kind.service_name());
            }
            false
        });
    }
}

impl Endpoint {
    fn refresh_matches(&self) {
        while let Some(status) = self.writer.try_recv_status() {
            if let DataWriterStatus::PublicationMatched { current, reader, .. } = status {
                let mut m = self.matched.borrow_mut();
                if current.count_change() > 0 {
                    m.insert(reader);
                } else if current.count_change() < 0 {
                    m.remove(&reader);
                }
            }
        }
    }
}

fn encode<R: Serialize>(resp: &R, to: &ReplyTo, service: &'static str) -> Result<RawReply, ServiceError> {
    rpc::encode_reply(resp, to)
        .map(|b| RawReply(b.into()))
        .map_err(|e| ServiceError::Reply { service, detail: e.to_string() })
}
