//! The channels a viewer sees, in the order of their ids (1-based), with their schemas.
//!
//! Every message is JSON (`json` message encoding) described by a JSON Schema (`jsonschema`
//! schema encoding). The `foxglove.*` schema names are Foxglove's well-known schemas, which its
//! 3-D, Log and Plot panels draw without any setup; the `reprise.*` ones are the log's own
//! records, field for field.

use serde_json::{json, Value};

/// One channel: topic, schema name and the JSON Schema of its messages.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ChannelSpec {
    /// Topic name.
    pub topic: &'static str,
    /// Schema name (`foxglove.SceneUpdate`, `reprise.SlaveState`, ...).
    pub schema_name: &'static str,
}

/// A channel by what it carries; `as usize` is its index in [`CHANNELS`], the id is one more.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Channel {
    /// The master's state as the loop saw it.
    Master,
    /// The slave's state as the loop saw it.
    Slave,
    /// The commands sent to both devices.
    Command,
    /// The supervisor's mode and whether a take runs.
    Mode,
    /// The probe's four values and their names.
    Aux,
    /// The tick's events (only on ticks that have some).
    Events,
    /// Flat numeric signals for plots.
    Signals,
    /// The 3-D scene (`foxglove.SceneUpdate`).
    Scene,
    /// Frames (`foxglove.FrameTransform`).
    Transforms,
    /// Mode changes and events as text (`foxglove.Log`).
    Log,
}

impl Channel {
    /// Every channel, in id order.
    pub const ALL: [Channel; 10] = [
        Channel::Master,
        Channel::Slave,
        Channel::Command,
        Channel::Mode,
        Channel::Aux,
        Channel::Events,
        Channel::Signals,
        Channel::Scene,
        Channel::Transforms,
        Channel::Log,
    ];

    /// The channel's id (1-based, as written to MCAP and advertised live).
    pub fn id(self) -> u16 {
        self as u16 + 1
    }

    /// The channel with id `id`.
    pub fn from_id(id: u64) -> Option<Channel> {
        usize::try_from(id)
            .ok()
            .and_then(|i| i.checked_sub(1))
            .and_then(|i| Self::ALL.get(i).copied())
    }

    /// Topic and schema name.
    pub fn spec(self) -> ChannelSpec {
        let (topic, schema_name) = match self {
            Channel::Master => ("/reprise/master", "reprise.MasterState"),
            Channel::Slave => ("/reprise/slave", "reprise.SlaveState"),
            Channel::Command => ("/reprise/command", "reprise.Commands"),
            Channel::Mode => ("/reprise/mode", "reprise.Mode"),
            Channel::Aux => ("/reprise/aux", "reprise.Aux"),
            Channel::Events => ("/reprise/events", "reprise.Events"),
            Channel::Signals => ("/reprise/signals", "reprise.Signals"),
            Channel::Scene => ("/scene", "foxglove.SceneUpdate"),
            Channel::Transforms => ("/tf", "foxglove.FrameTransform"),
            Channel::Log => ("/log", "foxglove.Log"),
        };
        ChannelSpec { topic, schema_name }
    }

    /// The JSON Schema of the channel's messages.
    pub fn schema(self) -> Value {
        let num = json!({"type": "number"});
        let boolean = json!({"type": "boolean"});
        let vec3 = json!({"type": "array", "items": num, "minItems": 3, "maxItems": 3});
        let xyz = json!({"type": "object", "properties": {"x": num, "y": num, "z": num}});
        let quat =
            json!({"type": "object", "properties": {"x": num, "y": num, "z": num, "w": num}});
        let time = json!({"type": "object", "properties": {"sec": num, "nsec": num}});
        let stamp = json!({"type": "object", "properties": {"seq": num, "device_time_ns": num}});
        let head = |state: Value| {
            json!({"type": "object", "properties": {
                "tick": num, "time_ns": num, "fresh": boolean, "state": state}})
        };
        let color =
            json!({"type": "object", "properties": {"r": num, "g": num, "b": num, "a": num}});
        let pose = json!({"type": "object", "properties": {"position": xyz, "orientation": quat}});
        let shape = json!({"type": "array", "items": {"type": "object", "properties": {
            "pose": pose, "size": xyz, "color": color}}});
        match self {
            Channel::Master => head(json!({"type": "object", "properties": {
                "stamp": stamp, "position_m": vec3, "velocity_mps": vec3,
                "orientation": {"type": "array", "items": num, "description": "quaternion i, j, k, w"},
                "buttons": num, "in_inkwell": boolean, "force_n": vec3}})),
            Channel::Slave => head(json!({"type": "object", "properties": {
                "stamp": stamp, "position_m": vec3, "velocity_mps": vec3, "joint_rad": vec3,
                "joint_velocity_radps": vec3, "contact_force_n": vec3, "applied_force_n": vec3,
                "saturated": boolean}})),
            Channel::Command => json!({"type": "object", "properties": {
                "tick": num, "time_ns": num,
                "slave": {"description": "\"Idle\" or {\"Impedance\": {position_m, velocity_mps, stiffness_n_per_m, damping_ns_per_m, feedforward_n}}"},
                "master": {"type": "object", "properties": {"force_n": vec3}},
                "slave_ok": boolean, "master_ok": boolean}}),
            Channel::Mode => json!({"type": "object", "properties": {
                "tick": num, "time_ns": num, "mode": {"type": "string"}, "code": num,
                "in_take": boolean}}),
            Channel::Aux => json!({"type": "object", "properties": {
                "tick": num, "time_ns": num, "values": {"type": "array", "items": num},
                "names": {"type": "array", "items": {"type": "string"}}}}),
            Channel::Events => json!({"type": "object", "properties": {
                "tick": num, "time_ns": num, "events": {"type": "array"},
                "text": {"type": "array", "items": {"type": "string"}}, "dropped": num}}),
            Channel::Signals => json!({"type": "object", "properties": {
                "t_s": num, "tip": xyz, "setpoint": xyz, "master_mapped": xyz,
                "tracking_error_m": num, "contact_force_n": num, "applied_force_n": num,
                "master_force_n": num, "skill_phase_rad": num, "operator_phase_rad": num,
                "period_s": num, "mode_code": num}}),
            Channel::Scene => json!({"type": "object", "properties": {
                "deletions": {"type": "array", "items": {"type": "object", "properties": {
                    "timestamp": time, "type": num, "id": {"type": "string"}}}},
                "entities": {"type": "array", "items": {"type": "object", "properties": {
                    "timestamp": time, "frame_id": {"type": "string"}, "id": {"type": "string"},
                    "lifetime": time, "frame_locked": boolean,
                    "metadata": {"type": "array"}, "arrows": {"type": "array"},
                    "cubes": shape, "spheres": shape,
                    "cylinders": {"type": "array", "items": {"type": "object", "properties": {
                        "pose": pose, "size": xyz, "bottom_scale": num, "top_scale": num,
                        "color": color}}},
                    "lines": {"type": "array", "items": {"type": "object", "properties": {
                        "type": num, "pose": pose, "thickness": num, "scale_invariant": boolean,
                        "points": {"type": "array", "items": xyz}, "color": color,
                        "colors": {"type": "array"}, "indices": {"type": "array"}}}},
                    "triangles": {"type": "array"}, "texts": {"type": "array"},
                    "models": {"type": "array"}}}}}}),
            Channel::Transforms => json!({"type": "object", "properties": {
                "timestamp": time, "parent_frame_id": {"type": "string"},
                "child_frame_id": {"type": "string"}, "translation": xyz, "rotation": quat}}),
            Channel::Log => json!({"type": "object", "properties": {
                "timestamp": time, "level": num, "message": {"type": "string"},
                "name": {"type": "string"}, "file": {"type": "string"}, "line": num}}),
        }
    }
}

/// Topic and schema of every channel, in id order.
pub fn channel_specs() -> [ChannelSpec; 10] {
    Channel::ALL.map(Channel::spec)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ids_and_topics_are_unique_and_invert() {
        let specs = channel_specs();
        for (i, c) in Channel::ALL.iter().enumerate() {
            assert_eq!(usize::from(c.id()), i + 1);
            assert_eq!(Channel::from_id(u64::from(c.id())), Some(*c));
            assert!(specs.iter().filter(|s| s.topic == c.spec().topic).count() == 1);
        }
        assert_eq!(Channel::from_id(0), None);
        assert_eq!(Channel::from_id(11), None);
    }
}
