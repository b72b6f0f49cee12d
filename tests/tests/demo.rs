//! `reprise demo` end to end with short settings: the JSON summary says four takes
//! were recorded, every complete autonomous cycle entered all four holes, the operator took over
//! and the hand-over jump stayed below 1 mm — directly and through the network backend on
//! loopback (the demo's default), and the same seed gives the same summary.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use reprise_cell::demo::{self, DemoOptions, DemoSummary};

/// Short settings: the default operator (8 s cycle), two autonomous cycles around the takeover.
fn short(out: &std::path::Path, network: bool) -> DemoOptions {
    DemoOptions {
        seed: 3,
        takes: 4,
        cycles: 2,
        out_dir: out.to_path_buf(),
        network,
        realtime: false,
        cycle_period_s: 8.0,
        impairment: None,
        live: None,
        ..DemoOptions::default()
    }
}

fn check(s: &DemoSummary) {
    assert_eq!(s.takes.len(), 4, "four takes recorded");
    // The mix the paper describes: one from another hole, one aborted.
    assert!(s.takes.iter().any(|t| t.start_hole != 0));
    assert!(s.takes.iter().any(|t| t.aborted));
    // Two hand-overs: the first cut by the takeover, the second run to its end from wherever
    // the operator left the slave.
    assert_eq!(s.segments.len(), 2, "{:#?}", s.segments);
    assert_eq!(s.segments[0].ended_by, "takeover");
    assert_eq!(s.segments[1].ended_by, "finished");
    assert_eq!(s.takeovers, 1);
    assert_eq!(s.trips, 0);
    // `cycles` complete cycles in all: ⌈2/2⌉ − 1 = 0 before the takeover, 2 after.
    assert_eq!(s.autonomous_cycles, 2, "{:#?}", s.segments);
    assert_eq!(
        s.cycles_with_all_four, s.autonomous_cycles,
        "{:#?}",
        s.segments
    );
    // Bumpless: the commanded slave position is continuous at every switch.
    assert!(s.worst_jump_m < 1e-3, "worst jump {} m", s.worst_jump_m);
    // ... and so is its velocity (measured 1.4 mm/s at the skill's start in the direct demo).
    assert!(
        s.worst_velocity_jump_mps < 1e-2,
        "worst velocity jump {} m/s",
        s.worst_velocity_jump_mps
    );
    assert!(s.files.summary.exists() && s.files.skill.exists() && s.files.skill_json.exists());
    for f in s.files.figures.iter().chain(&s.files.mcap) {
        assert!(f.exists(), "{}", f.display());
    }
    for t in &s.takes {
        assert!(t.csv.exists());
    }
    check_run_mcap(&s.files.run_log.with_extension("mcap"));
    // The summary on disk is the one returned.
    let back: DemoSummary =
        serde_json::from_str(&std::fs::read_to_string(&s.files.summary).unwrap()).unwrap();
    assert_eq!(back.takes, s.takes);
}

/// The run's MCAP follows the skill: the predicted path of each hand-over's cycle is drawn and
/// the skill's phase is plotted while it commands the slave, in [0, 2π).
fn check_run_mcap(path: &std::path::Path) {
    let bytes = std::fs::read(path).unwrap();
    let (mut paths, mut phased, mut autonomous) = (0, 0, 0);
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        let v: serde_json::Value = serde_json::from_slice(&m.data).unwrap();
        match m.channel.topic.as_str() {
            "/scene" => {
                for e in v["entities"].as_array().unwrap() {
                    if e["id"] == "predicted_path" {
                        assert!(e["lines"][0]["points"].as_array().unwrap().len() > 100);
                        paths += 1;
                    }
                }
            }
            "/reprise/signals" => {
                let code = v["mode_code"].as_u64().unwrap();
                // auto-starting (4) and auto-running (5): the skill commands.
                if code == 4 || code == 5 {
                    autonomous += 1;
                    let p = v["skill_phase_rad"]
                        .as_f64()
                        .expect("a phase while the skill runs");
                    assert!((0.0..std::f64::consts::TAU).contains(&p), "{p}");
                    phased += 1;
                } else {
                    assert!(v["skill_phase_rad"].is_null());
                }
            }
            _ => {}
        }
    }
    assert!(paths > 0, "no predicted path in {}", path.display());
    assert!(autonomous > 1000 && phased == autonomous);
}

#[test]
fn the_demo_records_learns_runs_and_hands_over_without_a_jump() {
    let dir = tempfile::tempdir().unwrap();
    let s = demo::run(&short(&dir.path().join("a"), false), &mut |_| {}).unwrap();
    check(&s);
    assert!(s.link.is_none());
}

#[test]
fn the_demo_over_the_network_backend_on_loopback_is_deterministic() {
    let dir = tempfile::tempdir().unwrap();
    let a = demo::run(&short(&dir.path().join("a"), true), &mut |_| {}).unwrap();
    check(&a);
    let link = a.link.as_ref().expect("link statistics over the network");
    assert!(link.states > 0 && link.server_commands_applied > 0);
    assert_eq!(link.links_lost, 0);
    assert_eq!(link.server_watchdog_trips, 0);
    let b = demo::run(&short(&dir.path().join("b"), true), &mut |_| {}).unwrap();
    assert_eq!(a.segments, b.segments, "same seed, same run");
    assert_eq!(a.switches, b.switches);
}
