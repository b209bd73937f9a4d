"""Independent reference for the Rust message layer: rosbags (CDR, .msg parsing, RIHS01 hashes)
and mcap_ros2 (schema-driven decoding, as Foxglove-style MCAP readers do it).

Reads a JSON list of requests on stdin and writes a JSON list of answers (same order) on stdout.
A request is an object with "op" and "type" (e.g. "sensor_msgs/msg/Image"):

  serialize       {"msg": <fields as JSON>}  -> {"hex": CDR bytes from rosbags}
  deserialize     {"hex": CDR bytes}         -> {"msg": fields as decoded by rosbags}
  parse_msgdef    {"text": ros2msg text}     -> {"types": {name: bool}} whether each type parsed
                                                from the text equals the Humble store's definition
  mcap_decode     {"text": ros2msg, "hex"}   -> {"msg": fields as mcap_ros2 decodes them with
                                                only that schema text}
  type_hash       {}                          -> {"hash": RIHS01 from the Jazzy store}

A failing request answers {"error": "..."} so the Rust side can show it.
"""

import json
import sys
import traceback

import numpy as np
from mcap.records import Schema
from mcap_ros2.decoder import DecoderFactory
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.base import Nodetype

HUMBLE = get_typestore(Stores.ROS2_HUMBLE)
JAZZY = get_typestore(Stores.ROS2_JAZZY)

NUMPY_DTYPES = {
    "bool": np.bool_,
    "byte": np.uint8,
    "char": np.uint8,
    "int8": np.int8,
    "uint8": np.uint8,
    "int16": np.int16,
    "uint16": np.uint16,
    "int32": np.int32,
    "uint32": np.uint32,
    "int64": np.int64,
    "uint64": np.uint64,
    "float32": np.float32,
    "float64": np.float64,
}


def build(typename, value):
    """Builds a rosbags message of `typename` from its JSON form (field name -> value)."""
    _, fields = HUMBLE.fielddefs[typename]
    kwargs = {}
    for name, desc in fields:
        kwargs[name] = build_field(desc, value[name])
    return HUMBLE.types[typename](**kwargs)


def build_field(desc, value):
    kind, rest = desc
    if kind == Nodetype.BASE:
        return value
    if kind == Nodetype.NAME:
        return build(rest, value)
    (elem_kind, elem_rest), _count = rest
    if elem_kind == Nodetype.BASE and elem_rest[0] != "string":
        return np.array(value, dtype=NUMPY_DTYPES[elem_rest[0]])
    return [build_field((elem_kind, elem_rest), v) for v in value]


def to_json(value):
    """Plain JSON form of a rosbags dataclass or an mcap_ros2 SimpleNamespace."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, (bytes, bytearray, memoryview)):
        return list(bytes(value))
    if isinstance(value, (list, tuple)) or type(value).__name__ == "array":
        return [to_json(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    if hasattr(value, "__msgtype__"):
        # Fields as the store defines them: leaves out constants such as DiagnosticStatus.OK.
        _, fields = HUMBLE.fielddefs[value.__msgtype__]
        return {name: to_json(getattr(value, name)) for name, _ in fields}
    if hasattr(value, "__slots__"):  # mcap_ros2 message classes
        return {k: to_json(getattr(value, k)) for k in value.__slots__}
    return value


def handle(req):
    op, typename = req["op"], req["type"]
    if op == "serialize":
        msg = build(typename, req["msg"])
        return {"hex": bytes(HUMBLE.serialize_cdr(msg, typename)).hex()}
    if op == "deserialize":
        return {"msg": to_json(HUMBLE.deserialize_cdr(bytes.fromhex(req["hex"]), typename))}
    if op == "parse_msgdef":
        parsed = get_types_from_msg(req["text"], typename)
        return {"types": {name: parsed[name] == HUMBLE.fielddefs[name] for name in parsed}}
    if op == "mcap_decode":
        schema = Schema(id=1, name=typename, encoding="ros2msg", data=req["text"].encode())
        decoder = DecoderFactory().decoder_for("cdr", schema)
        return {"msg": to_json(decoder(bytes.fromhex(req["hex"])))}
    if op == "type_hash":
        return {"hash": JAZZY.hash_rihs01(typename)}
    raise ValueError(f"unknown op {op!r}")


def main():
    answers = []
    for req in json.load(sys.stdin):
        try:
            answers.append(handle(req))
        except Exception:  # report every failure back to the Rust test, with its traceback
            answers.append({"error": traceback.format_exc()})
    json.dump(answers, sys.stdout)


if __name__ == "__main__":
    main()
