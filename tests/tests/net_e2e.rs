//! The demo end to end over an impaired network: the teleoperated takes are recorded
//! and the skill is run through the network backend on loopback (127.0.0.1) with 5 % loss and
//! 2 ms ± 1 ms delay on both directions, and still every full take and every complete
//! autonomous cycle enters all four holes, with no watchdog trip and no lost link; and a second
//! run with the same seeds writes the same logs, byte for byte.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use reprise_cell::demo::{self, DemoOptions};
use reprise_hal::net::Impairment;

#[test]
fn takes_and_skill_survive_five_percent_loss_and_two_ms_delay() {
    let dir = tempfile::tempdir().unwrap();
    let impairment: Impairment = "loss=0.05,delay=2ms,jitter=1ms,seed=7".parse().unwrap();
    let opts = DemoOptions {
        seed: 3,
        takes: 4,
        cycles: 2,
        out_dir: dir.path().join("impaired"),
        network: true,
        realtime: false,
        cycle_period_s: 8.0,
        impairment: Some(impairment),
        live: None,
        ..DemoOptions::default()
    };
    let t0 = std::time::Instant::now();
    let s = demo::run(&opts, &mut |_| {}).unwrap();
    let link = s.link.as_ref().expect("link statistics over the network");
    eprintln!(
        "impaired demo: {:.1} s simulated in {:.1} s wall; takes {:?}; {}/{} cycles with all four; link {link:?}",
        s.sim_time_s,
        t0.elapsed().as_secs_f64(),
        s.takes.iter().map(|t| (t.aborted, t.holes)).collect::<Vec<_>>(),
        s.cycles_with_all_four,
        s.autonomous_cycles,
    );

    // The takes: four recorded, every full one entered all four holes.
    assert_eq!(s.takes.len(), 4, "four takes recorded");
    assert!(s.takes.iter().any(|t| t.aborted));
    for t in s.takes.iter().filter(|t| !t.aborted) {
        assert_eq!(t.holes, 4, "take {} entered {} hole(s)", t.index, t.holes);
    }
    // The skill, over the impaired network for several cycles, each entering all four holes.
    assert!(s.autonomous_cycles >= 2, "{:#?}", s.segments);
    assert_eq!(
        s.cycles_with_all_four, s.autonomous_cycles,
        "{:#?}",
        s.segments
    );
    assert_eq!(s.takeovers, 1);
    assert_eq!(s.trips, 0);
    assert!(s.worst_jump_m < 1e-3, "worst jump {} m", s.worst_jump_m);
    // ... and so is its velocity (measured 1.4 mm/s at the skill's start in the direct demo).
    assert!(
        s.worst_velocity_jump_mps < 2e-2,
        "worst velocity jump {} m/s",
        s.worst_velocity_jump_mps
    );

    // The impairment was really applied, at about its rate, and the link held.
    assert!(link.states > 0 && link.server_commands_applied > 0);
    assert!(link.impair_dropped > 0, "{link:?}");
    assert!(link.lost > 0 && link.server_lost > 0, "{link:?}");
    // States offered = received + lost + late (a late State is dropped, newest wins, and is
    // not lost); Commands offered = sent (after the impairer) + lost.
    let state_loss = link.lost as f64 / (link.received + link.lost + link.late) as f64;
    let command_loss = link.server_lost as f64 / (link.sent + link.server_lost) as f64;
    for (what, rate) in [("states", state_loss), ("commands", command_loss)] {
        assert!(
            (0.035..0.065).contains(&rate),
            "{what} lost at {:.2} %, not about 5 %: {link:?}",
            rate * 100.0
        );
    }
    // The sequence gaps are the datagrams the impairers dropped, give or take a few (at the
    // ends of sessions, and datagrams rejected on arrival): the link itself lost no more.
    let gaps = link.lost + link.server_lost;
    assert!(
        gaps.abs_diff(link.impair_dropped) <= 20,
        "gaps {gaps}, dropped {}: {link:?}",
        link.impair_dropped
    );
    assert_eq!(link.links_lost, 0, "{link:?}");
    assert_eq!(link.server_watchdog_trips, 0, "{link:?}");
    assert_eq!(s.options.impairment, Some(impairment));

    // Reproducible, impairment included: blocking calls (handshake, lifecycle requests) wait
    // on the network's own time through the client's waiter, never on the wall clock, so the
    // same seed gives the same logs, byte for byte.
    let again = demo::run(
        &DemoOptions {
            out_dir: dir.path().join("again"),
            ..opts.clone()
        },
        &mut |_| {},
    )
    .unwrap();
    for (a, b) in [
        (&s.files.record_log, &again.files.record_log),
        (&s.files.run_log, &again.files.run_log),
    ] {
        assert!(
            std::fs::read(a).unwrap() == std::fs::read(b).unwrap(),
            "{} and {} differ",
            a.display(),
            b.display()
        );
    }
    assert_eq!(again.link, s.link);
}
