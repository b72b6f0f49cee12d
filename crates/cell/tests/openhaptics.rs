//! The cell on OpenHaptics devices, end to end in-process, against the stand-in HD library
//! (`reprise_test_support::fake_hd`): cell files with `backend = "openhaptics"` and
//! `library_path` pointing at the stand-in record takes and run a skill, with backends mixed per
//! device, and the bring-up survey reports the devices. The stand-in's scheduler runs on the wall
//! clock, so these runs are real-time (`[loop] pacing = "sleep"`) and a few seconds long; they
//! assert only what holds however late a tick is.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use reprise_cell::bringup::{encoder_reset_prompts, survey};
use reprise_cell::devices;
use reprise_cell::session::{Driver, DriverControl, Idle, Session};
use reprise_cell::Config;
use reprise_hal::{Device, DeviceModel};
use reprise_learn::{learn, Demonstration, LearnOptions, SkillKind};
use reprise_runtime::command::Command;
use reprise_runtime::log::read_log;
use reprise_runtime::{clock_for, Mode, RunLimit, TickOutput};
use reprise_sim::OperatorTruth;
use reprise_test_support::fake_hd::{Fake, OMNI, PREMIUM};
use std::path::Path;
use std::time::Duration;

fn fake(test: &str) -> Fake {
    Fake::new(Path::new(env!("CARGO_TARGET_TMPDIR")), test)
}

/// A real-time cell with the device sections `devices`. The stand-in's scheduler thread shares
/// a loaded machine with the loop: allow it stalls of up to 0.5 s before a state counts as stale.
fn cell(devices: &str) -> Config {
    let text = format!(
        "[loop]\npacing = \"sleep\"\n[safety]\nstale_ticks = 500\nwatchdog_ms = 1000.0\n{devices}"
    );
    Config::from_toml_str(&text).unwrap_or_else(|e| panic!("{e}\n{text}"))
}

/// An `[role]` section for the stand-in's device `name`, with `extra` keys in `[role.hd]`.
fn oh(role: &str, name: &str, fake: &Fake, extra: &str) -> String {
    format!(
        "[{role}]\nbackend = \"openhaptics\"\nname = \"{name}\"\n[{role}.hd]\nlibrary_path = {:?}\n\
         watchdog_s = 0.5\nhandshake_timeout_s = 3.0\n{extra}",
        fake.path().display().to_string()
    )
}

fn limit_s(s: f64) -> RunLimit {
    RunLimit {
        max_ticks: None,
        max_duration_s: Some(s),
    }
}

#[test]
fn record_reads_an_openhaptics_master_beside_a_simulated_slave_and_its_button_toggles_a_take() {
    let fake = fake("cell-record");
    fake.set_state(OMNI, [0.0; 3], [0.0; 3], true);
    fake.set_missing(OMNI, 0x2504); // an older unit without HD_DEVICE_SERIAL_NUMBER
    let cfg = cell(&format!(
        "{}[slave]\nbackend = \"sim\"\n",
        oh("master", OMNI, &fake, "")
    ));
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("rec.rlog");
    let clock = clock_for(&cfg.control_loop);
    let mut devs = devices::build(&cfg, clock.time_source(), true).unwrap();
    devs.start().unwrap();
    assert_eq!(devs.master.info().backend, "openhaptics");
    assert_eq!(devs.master.info().model, DeviceModel::PhantomOmni);
    let w = devs.warnings();
    assert!(
        w.len() == 1 && w[0].starts_with("[master] HD_DEVICE_SERIAL_NUMBER"),
        "{w:?}"
    );
    let session = Session::new(&cfg, devs, clock, &path, "test").unwrap();
    let out = std::thread::scope(|s| {
        // The operator: press the primary button (a take starts), release, press (it stops).
        s.spawn(|| {
            for (wait_ms, buttons) in [(400, 1), (150, 0), (350, 1), (150, 0)] {
                std::thread::sleep(Duration::from_millis(wait_ms));
                fake.set_buttons(OMNI, buttons, 0);
            }
        });
        session.run(Idle, limit_s(1.6), &mut |_| {}).unwrap()
    });
    let log = read_log(&path).unwrap();
    assert!(out.stats.ticks > 500, "{} ticks in 1.6 s", out.stats.ticks);
    assert_eq!(log.header.master.backend, "openhaptics");
    assert_eq!(log.header.slave.backend, "sim");
    assert_eq!(log.takes.len(), 1, "{:?}", log.takes);
    assert!(log.frames.iter().any(|f| f.master.buttons.primary()));
    assert!(
        log.frames.iter().all(|f| f.master.position_m.norm() < 1e-9),
        "the stylus was held at the origin"
    );
}

/// Starts the skill once teleoperation is engaged, and ends the session after `auto_ticks`
/// ticks of autonomy.
struct StartWhenEngaged {
    sent: bool,
    auto_ticks: u32,
}

impl Driver for StartWhenEngaged {
    fn tick(&mut self, out: &TickOutput, _: Option<&OperatorTruth>, ctl: &DriverControl) {
        if !self.sent && out.mode == Mode::TeleopEngaged {
            self.sent = ctl.send(Command::Start { cycles: None });
        }
        if matches!(out.mode, Mode::AutoStarting | Mode::AutoRunning) {
            self.auto_ticks = self.auto_ticks.saturating_sub(1);
            if self.auto_ticks == 0 {
                ctl.stop();
            }
        }
    }
}

#[test]
fn run_drives_the_openhaptics_slave_with_a_learned_skill() {
    let fake = fake("cell-run");
    // The operator's stylus held still (teleoperation engages), the slave free. A held stylus
    // does not follow the skill's guidance, which is a takeover at the default 12 mm: allow more.
    fake.set_state(OMNI, [0.0; 3], [0.0; 3], true);
    let cfg = cell(&format!(
        "[supervisor]\ntakeover_distance_m = 1.0\n{}{}",
        oh("master", OMNI, &fake, ""),
        oh("slave", PREMIUM, &fake, "encoder_reset = true\n")
    ));
    assert_eq!(encoder_reset_prompts(&cfg).len(), 1);
    let csv = include_bytes!("../../../examples/demos/take1.csv");
    let demo = Demonstration::from_csv_bytes("take1.csv", csv).unwrap();
    let skill = learn(
        &[demo],
        &LearnOptions::new(SkillKind::Rhythmic),
        &mut |_| {},
    )
    .unwrap()
    .skill;
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("run.rlog");
    let clock = clock_for(&cfg.control_loop);
    let mut devs = devices::build(&cfg, clock.time_source(), true).unwrap();
    devs.start().unwrap();
    assert_eq!(
        fake.int_of("fakehd_resets_while_running", PREMIUM),
        0,
        "the encoder reset ran before the servo loop"
    );
    let mut session = Session::new(&cfg, devs, clock, &path, "test").unwrap();
    session.set_skill(&skill).unwrap();
    session
        .run(
            StartWhenEngaged {
                sent: false,
                auto_ticks: 1500,
            },
            limit_s(8.0),
            &mut |_| {},
        )
        .unwrap();
    let log = read_log(&path).unwrap();
    assert_eq!(log.header.slave.backend, "openhaptics");
    let auto: Vec<_> = log
        .frames
        .iter()
        .filter(|f| matches!(f.mode, Mode::AutoStarting | Mode::AutoRunning))
        .collect();
    let mut modes: Vec<(Mode, usize)> = Vec::new();
    for f in &log.frames {
        match modes.last_mut() {
            Some((m, n)) if *m == f.mode => *n += 1,
            _ => modes.push((f.mode, 1)),
        }
    }
    let events: Vec<_> = log
        .frames
        .iter()
        .flat_map(|f| f.events.iter().cloned())
        .collect();
    assert!(
        auto.len() >= 1000,
        "{} autonomous ticks; modes {modes:?}; events {events:?}",
        auto.len()
    );
    let moved = auto
        .iter()
        .map(|f| (f.slave.position_m - auto[0].slave.position_m).norm())
        .fold(0.0, f64::max);
    assert!(moved > 0.005, "the slave moved {moved} m under the skill");
    assert!(
        auto.iter()
            .all(|f| f.slave.contact_force_n == -f.slave.applied_force_n),
        "the hardware's contact estimate"
    );
}

#[test]
fn the_survey_reports_each_device_of_the_cell_and_a_missing_one_without_stopping() {
    let fake = fake("cell-survey");
    let cfg = cell(&format!(
        "{}{}",
        oh("master", OMNI, &fake, ""),
        oh("slave", PREMIUM, &fake, "")
    ));
    let found = survey(&cfg, &[], 0.2);
    assert_eq!(found.len(), 2);
    assert_eq!(
        (found[0].role, found[1].role),
        (Some("master"), Some("slave"))
    );
    let omni = found[0].probe.as_ref().unwrap();
    assert_eq!(omni.report.model, "PHANTOM Omni");
    assert_eq!(omni.report.calibration_styles, vec!["inkwell"]);
    assert_eq!(omni.report.info.role, reprise_hal::DeviceRole::Master);
    let premium = found[1].probe.as_ref().unwrap();
    assert_eq!(premium.report.calibration_styles, vec!["encoder-reset"]);
    assert!((premium.report.info.peak_force_n - 8.5).abs() < 1e-12);
    let found = survey(&cfg, &["no-such-device".to_owned()], 0.1);
    assert!(found[0].probe.is_none() && !found[0].ok());
    assert!(
        found[0].error.as_deref().unwrap().contains("Touch Setup"),
        "{:?}",
        found[0].error
    );
}
