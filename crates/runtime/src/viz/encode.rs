//! Frames to the viewer's messages: [`FrameEncoder`] turns each recorded tick into the JSON
//! messages of the [`Channel`]s. The MCAP export and the live server both use it, so a log opened
//! in Foxglove and the live view of the same run show the same channels.
//!
//! Per frame, in this order:
//! - the raw channels (`/reprise/master`, `slave`, `command`, `mode`, `aux`) and the flat
//!   `/reprise/signals`: every frame when [`VizOptions::raw_every_frame`] (the export, so every
//!   signal of the log round-trips), otherwise at the scene rate (the live view);
//! - `/reprise/events` and one `/log` message per event: every frame that has events, never
//!   decimated (the live server sees every frame the loop could queue);
//! - the moving parts of `/scene` (tip, peg, setpoint, the master's mapped position) and `/tf`
//!   (slave base → tip, slave base → master): at [`VizOptions::scene_rate_hz`] of log time;
//! - the still parts (world → slave base, the plate and its holes, the skill's predicted path):
//!   on the first frame, whenever the path changes and then once a second, so a viewer that
//!   seeks anywhere finds them within a second.
//!
//! Log time is the frame's loop time plus the recording's wall-clock start when the header has
//! one (virtual-time logs start at 0), so two exports of one log are identical.
//!
//! ## Frames and the derived signals
//! - `world` is z-up (Foxglove's convention); the slave base frame is y-up, so
//!   `world → slave_base` is a rotation of +90° about x. Everything is drawn in `slave_base`.
//! - The master's mapped position is `R s x_m + o` with the configured map's `R` and `s`; the
//!   offset `o` is captured from the slave setpoint on every engaged tick (engaging and the clutch
//!   move it), and is the configured offset before the first engage.
//! - With a skill ([`VizOptions::skill`]), at every engage of the skill (a frame entering
//!   `auto-starting`) the encoder restarts a copy of the skill from the measured slave state,
//!   exactly as the executor does, and steps it with the frames' time steps: that is
//!   `skill_phase_rad`; a second copy is rolled out for one cycle from the same state: that is
//!   the predicted path of the current cycle.
//! - JSON has no NaN or infinity: such values are written as `null`.

use super::channels::Channel;
use super::{Plate, VizError};
use crate::executor::{LearnedSkill, Primitive};
use crate::log::codec::mode_code;
use crate::log::{Frame, LogHeader};
use crate::tick::{Event, Mode};
use reprise_hal::{MasterToSlave, SlaveCommand, Vec3};
use reprise_learn::Skill;
use serde_json::{json, Value};

/// Still parts are re-published this often, ns of log time.
const STILL_EVERY_NS: u64 = 1_000_000_000;
/// Longest predicted path, s (a slower skill is drawn up to here).
const MAX_PREDICTION_S: f64 = 60.0;
/// Most points on the predicted path.
const MAX_PATH_POINTS: usize = 600;

/// What to publish.
#[derive(Debug, Clone)]
pub struct VizOptions {
    /// Rate of the moving parts of the scene (and, live, of every periodic channel), Hz of log
    /// time (default 30).
    pub scene_rate_hz: f64,
    /// Raw channels and signals on every frame (export) or at the scene rate (live).
    pub raw_every_frame: bool,
    /// The plate to draw, if known.
    pub plate: Option<Plate>,
    /// The skill the run executed, for its phase and predicted path.
    pub skill: Option<Skill>,
    /// The master→slave map (`R`, `s`, the offset before the first engage).
    pub map: MasterToSlave,
}

impl Default for VizOptions {
    fn default() -> Self {
        Self {
            scene_rate_hz: 30.0,
            raw_every_frame: true,
            plate: None,
            skill: None,
            map: MasterToSlave::default(),
        }
    }
}

impl VizOptions {
    /// Defaults with the master→slave map of the configuration recorded in `header` (its
    /// `teleop` section; the built-in map when the header has none).
    pub fn for_header(header: &LogHeader) -> Result<Self, VizError> {
        let map = match header.config.get("teleop") {
            Some(t) => serde_json::from_value::<crate::teleop::TeleopConfig>(t.clone())
                .map_err(|e| VizError::Header(format!("config.teleop: {e}")))?
                .map(),
            None => MasterToSlave::default(),
        };
        Ok(Self {
            map,
            ..Self::default()
        })
    }

    /// Check the figures.
    pub fn validate(&self) -> Result<(), VizError> {
        if !(self.scene_rate_hz.is_finite()
            && self.scene_rate_hz > 0.0
            && self.scene_rate_hz <= 1e4)
        {
            return Err(VizError::Option(format!(
                "scene_rate_hz = {} must be in (0, 10000]",
                self.scene_rate_hz
            )));
        }
        if let Some(p) = &self.plate {
            p.validate()?;
        }
        Ok(())
    }
}

/// One message for one channel.
#[derive(Debug, Clone, PartialEq)]
pub struct Message {
    /// The channel.
    pub channel: Channel,
    /// Log time, ns.
    pub log_time_ns: u64,
    /// JSON.
    pub data: Vec<u8>,
}

struct SkillTrack {
    phase: LearnedSkill,
    predictor: LearnedSkill,
    active: bool,
}

/// Turns frames into messages (see the module docs).
pub struct FrameEncoder {
    opts: VizOptions,
    aux_names: [String; 4],
    aux_keys: Vec<(usize, String)>,
    base_ns: u64,
    period_ns: u64,
    scene_every_ns: u64,
    next_scene_ns: Option<u64>,
    next_still_ns: Option<u64>,
    last_time_ns: Option<u64>,
    last_mode: Option<Mode>,
    offset_m: Vec3,
    skill: Option<SkillTrack>,
    path_m: Vec<Vec3>,
    path_changed: bool,
}

impl std::fmt::Debug for FrameEncoder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FrameEncoder")
            .field("scene_rate_hz", &self.opts.scene_rate_hz)
            .field("skill", &self.skill.is_some())
            .finish_non_exhaustive()
    }
}

fn time(ns: u64) -> Value {
    json!({"sec": ns / 1_000_000_000, "nsec": ns % 1_000_000_000})
}

fn xyz(v: &Vec3) -> Value {
    json!({"x": v.x, "y": v.y, "z": v.z})
}

fn color(r: f64, g: f64, b: f64, a: f64) -> Value {
    json!({"r": r, "g": g, "b": b, "a": a})
}

/// Identity orientation.
fn q_identity() -> Value {
    json!({"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0})
}

/// −90° about x: a cylinder's local z (its axis) along the slave base's y (up).
fn q_axis_up() -> Value {
    json!({"x": -std::f64::consts::FRAC_1_SQRT_2, "y": 0.0, "z": 0.0, "w": std::f64::consts::FRAC_1_SQRT_2})
}

fn pose(p: &Vec3, orientation: Value) -> Value {
    json!({"position": xyz(p), "orientation": orientation})
}

fn entity(id: &str, t_ns: u64, shapes: Value) -> Value {
    let mut e = json!({
        "timestamp": time(t_ns), "frame_id": "slave_base", "id": id,
        "lifetime": time(0), "frame_locked": false, "metadata": [],
        "arrows": [], "cubes": [], "spheres": [], "cylinders": [], "lines": [],
        "triangles": [], "texts": [], "models": []});
    if let (Some(e), Some(s)) = (e.as_object_mut(), shapes.as_object()) {
        for (k, v) in s {
            e.insert(k.clone(), v.clone());
        }
    }
    e
}

fn sphere(p: &Vec3, d_m: f64, c: Value) -> Value {
    json!({"pose": pose(p, q_identity()), "size": {"x": d_m, "y": d_m, "z": d_m}, "color": c})
}

/// A vertical cylinder whose axis centre is `centre`.
fn upright_cylinder(centre: &Vec3, d_m: f64, h_m: f64, c: Value) -> Value {
    json!({"pose": pose(centre, q_axis_up()), "size": {"x": d_m, "y": d_m, "z": h_m},
        "bottom_scale": 1.0, "top_scale": 1.0, "color": c})
}

fn transform(t_ns: u64, parent: &str, child: &str, p: &Vec3, rotation: Value) -> Value {
    json!({"timestamp": time(t_ns), "parent_frame_id": parent, "child_frame_id": child,
        "translation": xyz(p), "rotation": rotation})
}

/// A line of text for an event, and its `foxglove.Log` level (2 info, 3 warning, 4 error).
pub fn describe_event(e: &Event) -> (String, u8) {
    match e {
        Event::ModeChanged { from, to, cause } => (
            format!(
                "mode {} -> {} ({})",
                from.as_str(),
                to.as_str(),
                cause.describe()
            ),
            if *to == Mode::Hold { 3 } else { 2 },
        ),
        Event::TakeStarted => ("take started".into(), 2),
        Event::TakeStopped => ("take stopped".into(), 2),
        Event::Clamped { limit } => {
            let what = match limit {
                0 => "workspace",
                1 => "speed",
                2 => "force",
                3 => "master force",
                _ => "unknown",
            };
            (format!("safety clamped the {what} limit"), 3)
        }
        Event::Tripped(r) => (format!("safety tripped: {r:?}"), 4),
        Event::SkillSwapped { version, method } => (
            format!("skill version {version} ({}) took over", method.as_str()),
            2,
        ),
        Event::Adapted {
            verdict,
            version,
            method,
        } => (
            format!(
                "adaptation {} ({}, version {version})",
                verdict.as_str(),
                method.as_str()
            ),
            if *verdict == crate::tick::AdaptVerdict::Accepted {
                2
            } else {
                3
            },
        ),
        Event::DeviceError { role, kind } => (format!("{role:?} device error: {kind:?}"), 4),
    }
}

impl FrameEncoder {
    /// An encoder for frames of the log whose header is `header`.
    pub fn new(header: &LogHeader, opts: VizOptions) -> Result<Self, VizError> {
        opts.validate()?;
        let rate = if header.rate_hz.is_finite() && header.rate_hz > 0.0 {
            header.rate_hz
        } else {
            1000.0
        };
        let aux_keys = header
            .aux_names
            .iter()
            .enumerate()
            .filter(|(_, n)| !n.is_empty())
            .map(|(i, n)| {
                let key: String = n
                    .chars()
                    .map(|c| if c.is_ascii_alphanumeric() { c } else { '_' })
                    .collect();
                (i, key)
            })
            .collect();
        let skill = opts.skill.clone();
        let mut enc = Self {
            aux_names: header.aux_names.clone(),
            aux_keys,
            base_ns: header.start_time_unix_ns.unwrap_or(0),
            period_ns: (1e9 / rate).round().max(1.0) as u64,
            scene_every_ns: (1e9 / opts.scene_rate_hz).round().max(1.0) as u64,
            next_scene_ns: None,
            next_still_ns: None,
            last_time_ns: None,
            last_mode: None,
            offset_m: opts.map.offset_m,
            skill: None,
            path_m: Vec::new(),
            path_changed: false,
            opts,
        };
        enc.set_skill(skill.as_ref())?;
        enc.path_changed = false;
        Ok(enc)
    }

    /// The options.
    pub fn options(&self) -> &VizOptions {
        &self.opts
    }

    fn due(next: &mut Option<u64>, t: u64, every: u64) -> bool {
        match *next {
            Some(n) if t < n => false,
            _ => {
                *next = Some(t.saturating_add(every));
                true
            }
        }
    }

    /// Follow `skill` from now on (`None`: no skill phase, no predicted path).
    pub fn set_skill(&mut self, skill: Option<&Skill>) -> Result<(), VizError> {
        self.skill = match skill {
            Some(s) => Some(SkillTrack {
                phase: LearnedSkill::new(s).map_err(|e| VizError::Skill(e.to_string()))?,
                predictor: LearnedSkill::new(s).map_err(|e| VizError::Skill(e.to_string()))?,
                active: false,
            }),
            None => None,
        };
        self.path_m.clear();
        self.path_changed = true;
        Ok(())
    }

    /// Forget the previous run: its next loop's time starts again (a new session on one live
    /// server, or a second run in one process).
    fn restart(&mut self) {
        self.next_scene_ns = None;
        self.next_still_ns = None;
        self.last_time_ns = None;
        self.last_mode = None;
        self.offset_m = self.opts.map.offset_m;
        if let Some(tr) = self.skill.as_mut() {
            tr.active = false;
        }
    }

    /// Messages for frame `f`, appended to `out`. A frame earlier than the previous one starts
    /// a new run (the decimation and the skill tracking restart).
    pub fn encode(&mut self, f: &Frame, out: &mut Vec<Message>) -> Result<(), VizError> {
        if self.last_time_ns.is_some_and(|p| f.time_ns < p) {
            self.restart();
        }
        let t = self.base_ns.saturating_add(f.time_ns);
        let step_ns = match self.last_time_ns {
            Some(p) => f
                .time_ns
                .saturating_sub(p)
                .clamp(self.period_ns / 2, self.period_ns.saturating_mul(10)),
            None => self.period_ns,
        };
        let period_s = self
            .last_time_ns
            .map(|p| f.time_ns.saturating_sub(p) as f64 * 1e-9);
        self.last_time_ns = Some(f.time_ns);
        let setpoint = match &f.slave_cmd {
            SlaveCommand::Impedance(c) => Some(c.position_m),
            SlaveCommand::Idle => None,
        };
        let map = &self.opts.map;
        let scaled = map.rotation * f.master.position_m * map.scale;
        if f.mode == Mode::TeleopEngaged {
            if let Some(s) = setpoint {
                self.offset_m = s - scaled;
            }
        }
        let mapped = scaled + self.offset_m;
        let skill_phase = self.track_skill(f, step_ns as f64 * 1e-9);
        self.last_mode = Some(f.mode);
        let mut push = |channel: Channel, v: &Value| -> Result<(), VizError> {
            let data = serde_json::to_vec(v).map_err(|e| VizError::Encode(e.to_string()))?;
            out.push(Message {
                channel,
                log_time_ns: t,
                data,
            });
            Ok(())
        };
        let scene_due = Self::due(&mut self.next_scene_ns, f.time_ns, self.scene_every_ns);
        let still_due =
            Self::due(&mut self.next_still_ns, f.time_ns, STILL_EVERY_NS) || self.path_changed;
        self.path_changed = false;
        if self.opts.raw_every_frame || scene_due {
            let head = |fresh: bool, state: Value| json!({"tick": f.tick, "time_ns": f.time_ns, "fresh": fresh, "state": state});
            push(Channel::Master, &head(f.master_fresh, value(&f.master)))?;
            push(Channel::Slave, &head(f.slave_fresh, value(&f.slave)))?;
            push(
                Channel::Command,
                &json!({"tick": f.tick, "time_ns": f.time_ns, "slave": value(&f.slave_cmd),
                    "master": value(&f.master_cmd), "slave_ok": f.slave_cmd_ok,
                    "master_ok": f.master_cmd_ok}),
            )?;
            push(
                Channel::Mode,
                &json!({"tick": f.tick, "time_ns": f.time_ns, "mode": f.mode.as_str(),
                    "code": mode_code(f.mode), "in_take": f.in_take}),
            )?;
            push(
                Channel::Aux,
                &json!({"tick": f.tick, "time_ns": f.time_ns, "values": f.aux,
                    "names": self.aux_names}),
            )?;
            let mut aux = serde_json::Map::new();
            for (i, k) in &self.aux_keys {
                aux.insert(k.clone(), json!(f.aux.get(*i).copied()));
            }
            let tracking = setpoint.map(|s| (s - f.slave.position_m).norm());
            push(
                Channel::Signals,
                &json!({"t_s": f.time_s(), "tip": xyz(&f.slave.position_m),
                    "setpoint": setpoint.as_ref().map(xyz), "master_mapped": xyz(&mapped),
                    "tracking_error_m": tracking,
                    "contact_force_n": f.slave.contact_force_n.norm(),
                    "applied_force_n": f.slave.applied_force_n.norm(),
                    "master_force_n": f.master_cmd.force_n.norm(),
                    "skill_phase_rad": skill_phase, "aux": aux, "period_s": period_s,
                    "mode_code": mode_code(f.mode)}),
            )?;
        }
        if !f.events.is_empty() || f.events_dropped > 0 {
            let described: Vec<(String, u8)> = f.events.iter().map(describe_event).collect();
            let events: Vec<&Event> = f.events.iter().collect();
            let text: Vec<&str> = described.iter().map(|(s, _)| s.as_str()).collect();
            push(
                Channel::Events,
                &json!({"tick": f.tick, "time_ns": f.time_ns, "events": events, "text": text,
                    "dropped": f.events_dropped}),
            )?;
            for (message, level) in &described {
                push(
                    Channel::Log,
                    &json!({"timestamp": time(t), "level": level, "message": message,
                        "name": "reprise", "file": "", "line": 0}),
                )?;
            }
            if f.events_dropped > 0 {
                push(
                    Channel::Log,
                    &json!({"timestamp": time(t), "level": 3,
                        "message": format!("{} events dropped at tick {}", f.events_dropped, f.tick),
                        "name": "reprise", "file": "", "line": 0}),
                )?;
            }
        }
        if still_due {
            push(
                Channel::Transforms,
                &transform(
                    t,
                    "world",
                    "slave_base",
                    &Vec3::zeros(),
                    json!({"x": std::f64::consts::FRAC_1_SQRT_2, "y": 0.0, "z": 0.0,
                        "w": std::f64::consts::FRAC_1_SQRT_2}),
                ),
            )?;
            if let Some(p) = &self.opts.plate {
                push(
                    Channel::Scene,
                    &json!({"deletions": [], "entities": [plate_entity(p, t)]}),
                )?;
            }
            if !self.path_m.is_empty() {
                let points: Vec<Value> = self.path_m.iter().map(xyz).collect();
                let line = json!({"lines": [{"type": 0, "pose": pose(&Vec3::zeros(), q_identity()),
                    "thickness": 0.0015, "scale_invariant": false, "points": points,
                    "color": color(0.6, 0.2, 0.9, 0.9), "colors": [], "indices": []}]});
                push(
                    Channel::Scene,
                    &json!({"deletions": [], "entities": [entity("predicted_path", t, line)]}),
                )?;
            }
        }
        if scene_due {
            let tip = f.slave.position_m;
            let peg_d = self.opts.plate.map_or(0.008, |p| 2.0 * p.peg_radius_m);
            let peg_len = 0.04;
            let peg_centre = tip + Vec3::new(0.0, peg_len / 2.0, 0.0);
            let mut entities = vec![
                entity(
                    "tip",
                    t,
                    json!({"spheres": [sphere(&tip, peg_d * 1.4, color(1.0, 0.5, 0.0, 1.0))],
                        "cylinders": [upright_cylinder(&peg_centre, peg_d, peg_len,
                            color(0.8, 0.8, 0.85, 1.0))]}),
                ),
                entity(
                    "master",
                    t,
                    json!({"spheres": [sphere(&mapped, peg_d * 1.6, color(0.2, 0.5, 1.0, 0.6))]}),
                ),
            ];
            if let Some(s) = setpoint {
                entities.push(entity(
                    "setpoint",
                    t,
                    json!({"spheres": [sphere(&s, peg_d, color(0.1, 0.9, 0.3, 0.7))]}),
                ));
            }
            push(
                Channel::Scene,
                &json!({"deletions": [], "entities": entities}),
            )?;
            push(
                Channel::Transforms,
                &transform(t, "slave_base", "tip", &tip, q_identity()),
            )?;
            push(
                Channel::Transforms,
                &transform(t, "slave_base", "master", &mapped, q_identity()),
            )?;
        }
        Ok(())
    }

    /// Follow the skill: restart on an engage, step while it commands; its phase, if running.
    fn track_skill(&mut self, f: &Frame, dt_s: f64) -> Option<f64> {
        let tr = self.skill.as_mut()?;
        let running = matches!(f.mode, Mode::AutoStarting | Mode::AutoRunning);
        let was_auto = matches!(
            self.last_mode,
            Some(Mode::AutoStarting | Mode::AutoRunning | Mode::AutoFinishing)
        );
        if f.mode == Mode::AutoStarting && !was_auto {
            let (x, v) = (f.slave.position_m, f.slave.velocity_mps);
            tr.phase.reset(&x, &v);
            tr.active = true;
            tr.predictor.reset(&x, &v);
            let max_steps = (MAX_PREDICTION_S / dt_s.max(1e-6)).ceil() as usize;
            let mut points = vec![x];
            let mut k = 0usize;
            while tr.predictor.cycles_completed() < 1.0 - 1e-9 && k < max_steps {
                points.push(tr.predictor.step(dt_s).position_m);
                k += 1;
            }
            let every = points.len().div_ceil(MAX_PATH_POINTS).max(1);
            self.path_m = points.into_iter().step_by(every).collect();
            self.path_changed = true;
        }
        if !running {
            tr.active = false;
            return None;
        }
        if !tr.active {
            return None;
        }
        tr.phase.step(dt_s);
        Some(tr.phase.phase())
    }
}

fn plate_entity(p: &Plate, t: u64) -> Value {
    let centre = p.top_centre_m - Vec3::new(0.0, p.thickness_m / 2.0, 0.0);
    let side = 2.0 * p.half_size_m;
    let cube = json!({"pose": pose(&centre, q_identity()),
        "size": {"x": side, "y": p.thickness_m, "z": side}, "color": color(0.55, 0.55, 0.6, 0.5)});
    let holes: Vec<Value> = p
        .hole_centres_m
        .iter()
        .map(|c| {
            let axis = *c - Vec3::new(0.0, p.hole_depth_m / 2.0, 0.0);
            upright_cylinder(
                &axis,
                2.0 * p.hole_radius_m,
                p.hole_depth_m,
                color(0.1, 0.1, 0.12, 0.9),
            )
        })
        .collect();
    entity("plate", t, json!({"cubes": [cube], "cylinders": holes}))
}

/// Any of the log's records as a JSON value (NaN becomes `null`).
fn value<T: serde::Serialize>(v: &T) -> Value {
    serde_json::to_value(v).unwrap_or(Value::Null)
}
