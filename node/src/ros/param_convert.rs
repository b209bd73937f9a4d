//! Parameter values, descriptors and events in the rcl_interfaces wire types of ros2-client.

use ros2_client::parameters::raw;

use crate::params::{NumericRange, ParamDescriptor, ParamType, ParamValue};

fn empty_raw(ptype: ParamType) -> raw::ParameterValue {
    raw::ParameterValue {
        ptype: ptype as u8,
        boolean_value: false,
        int_value: 0,
        double_value: 0.0,
        string_value: String::new(),
        byte_array: Vec::new(),
        bool_array: Vec::new(),
        int_array: Vec::new(),
        double_array: Vec::new(),
        string_array: Vec::new(),
    }
}

/// Our value → rcl_interfaces/ParameterValue.
pub fn to_raw(v: &ParamValue) -> raw::ParameterValue {
    let mut r = empty_raw(v.param_type());
    match v {
        ParamValue::Bool(b) => r.boolean_value = *b,
        ParamValue::Integer(i) => r.int_value = *i,
        ParamValue::Double(d) => r.double_value = *d,
        ParamValue::String(s) => r.string_value = s.clone(),
        ParamValue::ByteArray(a) => r.byte_array = a.clone(),
        ParamValue::BoolArray(a) => r.bool_array = a.clone(),
        ParamValue::IntegerArray(a) => r.int_array = a.clone(),
        ParamValue::DoubleArray(a) => r.double_array = a.clone(),
        ParamValue::StringArray(a) => r.string_array = a.clone(),
    }
    r
}

/// rcl_interfaces/ParameterValue → our value; `None` for NOT_SET, an error for unknown types.
pub fn from_raw(r: &raw::ParameterValue) -> Result<Option<ParamValue>, String> {
    Ok(Some(match r.ptype {
        0 => return Ok(None),
        1 => ParamValue::Bool(r.boolean_value),
        2 => ParamValue::Integer(r.int_value),
        3 => ParamValue::Double(r.double_value),
        4 => ParamValue::String(r.string_value.clone()),
        5 => ParamValue::ByteArray(r.byte_array.clone()),
        6 => ParamValue::BoolArray(r.bool_array.clone()),
        7 => ParamValue::IntegerArray(r.int_array.clone()),
        8 => ParamValue::DoubleArray(r.double_array.clone()),
        9 => ParamValue::StringArray(r.string_array.clone()),
        t => return Err(format!("unknown parameter type {t}")),
    }))
}

pub fn descriptor_to_raw(d: &ParamDescriptor) -> raw::ParameterDescriptor {
    let (integer_range, floating_point_range) = match d.range {
        NumericRange::None => (vec![], vec![]),
        NumericRange::Integer { from, to, step } => {
            (vec![raw::IntegerRange { from_value: from, to_value: to, step: i64::try_from(step).unwrap_or(0) }], vec![])
        }
        NumericRange::Floating { from, to, step } => {
            (vec![], vec![raw::FloatingPointRange { from_value: from, to_value: to, step }])
        }
    };
    raw::ParameterDescriptor {
        name: d.name.clone(),
        r#type: d.param_type as u8,
        description: d.description.clone(),
        additional_constraints: d.additional_constraints.clone(),
        read_only: d.read_only,
        dynamic_typing: false,
        floating_point_range,
        integer_range,
    }
}

/// rcl_interfaces/ParameterEvent for accepted changes (all declared at start-up, so "changed").
pub fn parameter_event(node_fqn: &str, stamp_ns: i64, changes: &[(String, ParamValue)]) -> raw::ParameterEvent {
    raw::ParameterEvent {
        stamp: ros2_client::builtin_interfaces::Time::from_nanos(stamp_ns),
        node: node_fqn.to_string(),
        new_parameters: Vec::new(),
        changed_parameters: changes
            .iter()
            .map(|(name, v)| raw::Parameter { name: name.clone(), value: to_raw(v) })
            .collect(),
        deleted_parameters: Vec::new(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::params::ParamStore;

    #[test]
    fn value_round_trip() {
        for v in [
            ParamValue::Bool(true),
            ParamValue::Integer(-3),
            ParamValue::Double(0.5),
            ParamValue::String("x".into()),
            ParamValue::DoubleArray(vec![1.0]),
            ParamValue::StringArray(vec!["a".into()]),
        ] {
            assert_eq!(from_raw(&to_raw(&v)).unwrap(), Some(v.clone()));
        }
        assert_eq!(from_raw(&empty_raw(ParamType::NotSet)).unwrap(), None);
        let mut bad = empty_raw(ParamType::NotSet);
        bad.ptype = 42;
        assert!(from_raw(&bad).is_err());
    }

    #[test]
    fn descriptors_carry_ranges() {
        let s = ParamStore::new();
        let d = descriptor_to_raw(s.descriptor("online_learning.batch_size").unwrap());
        assert_eq!(d.r#type, ParamType::Integer as u8);
        assert_eq!((d.integer_range[0].from_value, d.integer_range[0].to_value), (1, 16));
        let d = descriptor_to_raw(s.descriptor("model.preset").unwrap());
        assert!(d.read_only);
        assert!(d.additional_constraints.contains("fast, paper"));
        let d = descriptor_to_raw(s.descriptor("confidence_threshold").unwrap());
        assert_eq!(d.floating_point_range[0].to_value, 1.0);
    }

    #[test]
    fn event_lists_changes() {
        let e = parameter_event("/stereo/sssmnet", 5, &[("publish_depth".into(), ParamValue::Bool(false))]);
        assert_eq!(e.node, "/stereo/sssmnet");
        assert_eq!(e.changed_parameters[0].name, "publish_depth");
        assert_eq!(e.changed_parameters[0].value.ptype, ParamType::Bool as u8);
    }
}
