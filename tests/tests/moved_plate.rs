//! `reprise demo --scenario moved-plate` end to end (direct devices, virtual clock): after the
//! plate is moved 4 mm and turned 3°, the learned skill misses; the operator takes over at the
//! miss; the cell adapts online, inside the one session (each correction is written beside the
//! log as it closes, adapted to on the adaptation thread, and the new version swapped in when
//! the skill is handed back), and the last rounds enter all four holes in every cycle. Every
//! decision and every swap is in the log. The same seed gives the same adaptation.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use reprise_cell::demo::{self, DemoOptions, Scenario};
use reprise_cell::moved_plate::{AdaptationSummary, MovedPlate};
use reprise_runtime::log::read_log;
use reprise_runtime::tick::{AdaptVerdict, SkillMethod};
use reprise_runtime::Event;

fn moved(out: &std::path::Path) -> DemoOptions {
    DemoOptions {
        seed: 1,
        cycles: 1,
        out_dir: out.to_path_buf(),
        network: false,
        scenario: Scenario::MovedPlate,
        moved_plate: MovedPlate {
            rounds: 3,
            ..MovedPlate::default()
        },
        ..DemoOptions::default()
    }
}

#[test]
fn the_moved_plate_is_missed_corrected_and_entered_again() {
    let dir = tempfile::tempdir().unwrap();
    let s = demo::run(&moved(dir.path()), &mut |_| {}).unwrap();
    let a = s.adaptation.clone().expect("the scenario's adaptation");
    println!("{}", a.line());
    // The learned skill misses the moved plate, and the operator took over at the miss.
    let first = a.cycles.first().unwrap();
    assert!(first.holes < 4, "{:?}", a.cycles);
    assert!(first.cut_by_takeover);
    assert_eq!((first.skill_version, first.adapted.as_deref()), (1, None));
    assert!(a.corrections >= 1);
    // Recovered: the last cycles run an adapted version and enter all four holes.
    let n = a.corrections_until_recovered.expect("recovered");
    assert!(n >= 1 && n <= a.corrections, "{n} of {}", a.corrections);
    let last = a.cycles.last().unwrap();
    assert_eq!(last.holes, 4, "{:?}", a.cycles);
    assert!(last.skill_version > 1 && last.adapted.is_some());
    assert!(a.cycles.iter().rev().take(2).all(|c| c.holes == 4));
    // One session: its log says which versions took over, how they were made, and every
    // decision of the adaptation.
    assert_eq!(a.logs.len(), 1);
    let log = read_log(a.logs.last().unwrap()).unwrap();
    let events: Vec<Event> = log
        .frames
        .iter()
        .flat_map(|f| f.events.iter().copied())
        .collect();
    let swapped: Vec<(u32, SkillMethod)> = events
        .iter()
        .filter_map(|e| match e {
            Event::SkillSwapped { version, method } => Some((*version, *method)),
            _ => None,
        })
        .collect();
    let decided: Vec<(AdaptVerdict, u32)> = events
        .iter()
        .filter_map(|e| match e {
            Event::Adapted {
                verdict, version, ..
            } => Some((*verdict, *version)),
            _ => None,
        })
        .collect();
    assert_eq!(decided.len(), a.corrections, "{decided:?}");
    let accepted: Vec<u32> = decided
        .iter()
        .filter(|(v, _)| *v == AdaptVerdict::Accepted)
        .map(|(_, n)| *n)
        .collect();
    let swapped_in: Vec<u32> = swapped.iter().map(|s| s.0).collect();
    assert_eq!(
        swapped_in, accepted,
        "every accepted version was swapped in"
    );
    let (v, m) = *swapped.last().unwrap();
    assert_eq!(v, last.skill_version);
    assert_eq!(Some(m.as_str()), last.adapted.as_deref());
    // Each correction was written beside the log as it closed.
    assert!(
        a.outcomes.iter().all(|o| o.csv.exists()),
        "{:?}",
        a.outcomes
    );
    assert!(a.versions_manifest.exists());
    // The summary on disk carries the object; the figure was drawn.
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&s.files.summary).unwrap()).unwrap();
    let back: AdaptationSummary = serde_json::from_value(json["adaptation"].clone()).unwrap();
    assert_eq!(back, a);
    assert!(json["adaptation"]["cycles"][0]["adapted"].is_null());
    assert!(s
        .files
        .figures
        .iter()
        .any(|f| f.ends_with("moved-plate.svg") && f.exists()));

    // Deterministic: the same seed adapts the same way.
    let dir2 = tempfile::tempdir().unwrap();
    let again = demo::run(&moved(dir2.path()), &mut |_| {}).unwrap();
    let b = again.adaptation.unwrap();
    assert_eq!(a.cycles, b.cycles);
    assert_eq!(a.corrections, b.corrections);
}

/// A skill that trips the safety layer on the moved plate (the plate also raised 4 mm, so the
/// missed dip presses on it): the supervisor holds; the operator, seeing the miss, grips the
/// stylus and engages from Hold, and once teleoperation has engaged guides the peg. That guidance
/// is a correction (it starts where teleoperation engaged, not in Hold or aligning), the cell
/// adapts to it, and the scenario goes on to recover.
#[test]
fn a_trip_on_the_moved_plate_is_corrected_from_hold() {
    use reprise_runtime::tick::{Cause, Mode};
    let dir = tempfile::tempdir().unwrap();
    let mut opts = moved(dir.path());
    opts.seed = 2;
    opts.moved_plate.shift_m[1] = 0.004;
    let s = demo::run(&opts, &mut |_| {}).unwrap();
    let a = s.adaptation.clone().expect("the scenario's adaptation");
    println!("{}", a.line());
    let first = a.cycles.first().unwrap();
    assert!(
        first.cut_by_trip && !first.cut_by_takeover && first.holes < 4,
        "the first cycle should end in a trip (if the learned skill no longer presses hard \
         enough on the raised plate, raise it further): {:?}",
        a.cycles
    );
    let log = read_log(a.logs.last().unwrap()).unwrap();
    let changes: Vec<(f64, Mode, Mode, Cause)> = log
        .frames
        .iter()
        .flat_map(|f| {
            f.events.iter().filter_map(move |e| match *e {
                Event::ModeChanged { from, to, cause } => Some((f.time_s(), from, to, cause)),
                _ => None,
            })
        })
        .collect();
    let trip = changes
        .iter()
        .position(|c| matches!(c, (_, Mode::AutoRunning, Mode::Hold, Cause::Trip(_))))
        .expect("a trip out of the autonomous run");
    let (engage_s, ..) = changes[trip + 1..]
        .iter()
        .copied()
        .find(|c| c.2 == Mode::TeleopEngaged)
        .expect("engaged again after the trip");
    assert!(
        matches!(
            changes.get(trip + 1),
            Some((_, Mode::Hold, Mode::TeleopAligning, Cause::Command))
        ),
        "{changes:?}"
    );
    // The correction starts where teleoperation engaged; the adaptation decided on it.
    let c = log.corrections();
    let first_correction = c.first().expect("a correction");
    let start_s = first_correction.span.start_time_ns as f64 * 1e-9;
    assert!((start_s - engage_s).abs() < 2e-3, "{start_s} vs {engage_s}");
    assert_eq!(
        a.outcomes.first().map(|o| o.round),
        Some(0),
        "{:?}",
        a.outcomes
    );
    assert!(a.corrections >= 1);
    assert!(a.corrections_until_recovered.is_some(), "{:?}", a.cycles);
    assert_eq!(a.cycles.last().map(|c| c.holes), Some(4));
}
