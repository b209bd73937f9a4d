"""rcl_interfaces types as ROS 2 maps them to DDS (rosidl_generator_dds_idl), for a Cyclone DDS
peer that talks to the node without ROS installed.

Service requests/replies come in two layouts:
* plain (rmw_fastrtps, DDS-RPC "enhanced"): the body alone; the request identity travels in
  inline QoS (related_sample_identity), which Python cyclonedds cannot set or read;
* rmw_cyclonedds: the body prefixed with `{uint64 guid; int64 seq}` (rmw_cyclonedds_cpp
  serdata.cpp writes `sd << wrap.header.guid; sd << wrap.header.seq;` before the message), the
  reply echoing the request's header. The `Cyclone*` types below are that layout, expressed as
  two leading struct fields (plain CDR, so the body starts 8-aligned at offset 16 either way).
"""

import types as types_mod
from dataclasses import dataclass

from cyclonedds.idl import IdlStruct
from cyclonedds.idl.types import float64, int32, int64, sequence, uint8, uint32, uint64

# rcl_interfaces/msg/ParameterType
NOT_SET, BOOL, INTEGER, DOUBLE, STRING = 0, 1, 2, 3, 4


@dataclass
class Time(IdlStruct, typename="builtin_interfaces::msg::dds_::Time_"):
    sec: int32
    nanosec: uint32


@dataclass
class ParameterValue(IdlStruct, typename="rcl_interfaces::msg::dds_::ParameterValue_"):
    type: uint8
    bool_value: bool
    integer_value: int64
    double_value: float64
    string_value: str
    byte_array_value: sequence[uint8]
    bool_array_value: sequence[bool]
    integer_array_value: sequence[int64]
    double_array_value: sequence[float64]
    string_array_value: sequence[str]


def value(v) -> ParameterValue:
    """A ParameterValue from a Python bool/int/float/str (the type follows the Python type)."""
    pv = ParameterValue(NOT_SET, False, 0, 0.0, "", [], [], [], [], [])
    if isinstance(v, bool):
        pv.type, pv.bool_value = BOOL, v
    elif isinstance(v, int):
        pv.type, pv.integer_value = INTEGER, v
    elif isinstance(v, float):
        pv.type, pv.double_value = DOUBLE, v
    elif isinstance(v, str):
        pv.type, pv.string_value = STRING, v
    else:
        raise TypeError(v)
    return pv


def python_value(pv: ParameterValue):
    return {
        NOT_SET: None,
        BOOL: pv.bool_value,
        INTEGER: pv.integer_value,
        DOUBLE: pv.double_value,
        STRING: pv.string_value,
    }.get(pv.type, ("unsupported type", pv.type))


@dataclass
class Parameter(IdlStruct, typename="rcl_interfaces::msg::dds_::Parameter_"):
    name: str
    value: ParameterValue


@dataclass
class SetParametersResult(IdlStruct, typename="rcl_interfaces::msg::dds_::SetParametersResult_"):
    successful: bool
    reason: str


@dataclass
class ListParametersResult(IdlStruct, typename="rcl_interfaces::msg::dds_::ListParametersResult_"):
    names: sequence[str]
    prefixes: sequence[str]


@dataclass
class FloatingPointRange(IdlStruct, typename="rcl_interfaces::msg::dds_::FloatingPointRange_"):
    from_value: float64
    to_value: float64
    step: float64


@dataclass
class IntegerRange(IdlStruct, typename="rcl_interfaces::msg::dds_::IntegerRange_"):
    from_value: int64
    to_value: int64
    step: uint64


@dataclass
class ParameterDescriptor(IdlStruct, typename="rcl_interfaces::msg::dds_::ParameterDescriptor_"):
    name: str
    type: uint8
    description: str
    additional_constraints: str
    read_only: bool
    dynamic_typing: bool
    floating_point_range: sequence[FloatingPointRange, 1]
    integer_range: sequence[IntegerRange, 1]


@dataclass
class ParameterEvent(IdlStruct, typename="rcl_interfaces::msg::dds_::ParameterEvent_"):
    stamp: Time
    node: str
    new_parameters: sequence[Parameter]
    changed_parameters: sequence[Parameter]
    deleted_parameters: sequence[Parameter]


def _service(name: str, request_fields: dict, response_fields: dict):
    """Builds the plain and the rmw_cyclonedds request/response types of service `name`."""
    types = {}
    for layout, prefix in (("plain", {}), ("cyclone", {"guid": uint64, "seq": int64})):
        for kind, fields in (("Request", request_fields), ("Response", response_fields)):
            annotations = {**prefix, **fields}
            cls = types_mod.new_class(
                f"{layout}_{name}_{kind}",
                (IdlStruct,),
                {"typename": f"rcl_interfaces::srv::dds_::{name}_{kind}_"},
                lambda ns, a=annotations: ns.update({"__annotations__": a}),
            )
            types[(layout, kind)] = dataclass(cls)
    return types


SERVICES = {
    "list_parameters": _service(
        "ListParameters", {"prefixes": sequence[str], "depth": uint64}, {"result": ListParametersResult}
    ),
    "get_parameters": _service(
        "GetParameters", {"names": sequence[str]}, {"values": sequence[ParameterValue]}
    ),
    "get_parameter_types": _service(
        "GetParameterTypes", {"names": sequence[str]}, {"types": sequence[uint8]}
    ),
    "set_parameters": _service(
        "SetParameters", {"parameters": sequence[Parameter]}, {"results": sequence[SetParametersResult]}
    ),
    "set_parameters_atomically": _service(
        "SetParametersAtomically", {"parameters": sequence[Parameter]}, {"result": SetParametersResult}
    ),
    "describe_parameters": _service(
        "DescribeParameters", {"names": sequence[str]}, {"descriptors": sequence[ParameterDescriptor]}
    ),
}
