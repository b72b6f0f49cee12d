//! Per-datagram cost of the wire protocol: seal (bincode encode + header + keyed BLAKE3 tag) and
//! open (length/magic checks + tag verification + bincode decode), for the two steady-state
//! messages: a State carrying both devices (server → client) and a slave Command
//! (client → server).
//!
//! `cargo bench -p reprise-hal --bench wire`

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use reprise_hal::net::codec::{decode, open, seal, MAX_DATAGRAM};
use reprise_hal::net::header::Header;
use reprise_hal::net::message::{CommandMsg, DeviceReport, StateMsg};
use reprise_hal::net::{Key, MessageKind};
use reprise_hal::{
    DeviceStatus, ImpedanceCommand, MasterState, SlaveCommand, SlaveState, Stamp, Vec3,
};
use std::hint::black_box;

fn state_msg() -> StateMsg {
    let stamp = Stamp {
        device_time_ns: 123_456_789_000,
        seq: 123_456,
    };
    let m = MasterState {
        stamp,
        position_m: Vec3::new(0.012, -0.034, 0.056),
        velocity_mps: Vec3::new(0.1, 0.2, -0.3),
        ..MasterState::default()
    };
    let s = SlaveState {
        stamp,
        position_m: Vec3::new(0.1, 0.02, -0.03),
        joint_rad: [0.1, 0.2, 0.3],
        ..SlaveState::default()
    };
    StateMsg {
        master: Some(DeviceReport {
            status: DeviceStatus::Enabled,
            state: Ok(m),
            held: false,
            command_error: None,
        }),
        slave: Some(DeviceReport {
            status: DeviceStatus::Enabled,
            state: Ok(s),
            held: false,
            command_error: None,
        }),
    }
}

fn command_msg() -> CommandMsg {
    CommandMsg {
        master: None,
        slave: Some(SlaveCommand::Impedance(ImpedanceCommand::hold(
            Vec3::new(0.01, 0.02, 0.03),
            Vec3::repeat(300.0),
            Vec3::repeat(5.0),
        ))),
    }
}

fn bench(c: &mut Criterion) {
    let key = Key::from_bytes([7; 32]);
    let mut buf = [0u8; MAX_DATAGRAM];
    let mut g = c.benchmark_group("wire");
    g.throughput(Throughput::Elements(1));

    let st = state_msg();
    let mut h = Header::new(MessageKind::State, 42, 1, 1);
    let n_state = seal(&key, &mut h, &st, &mut buf).unwrap_or(0);
    println!("State (master + slave) datagram: {n_state} bytes");
    g.bench_function("state_seal", |b| {
        b.iter(|| {
            let mut h = Header::new(MessageKind::State, 42, 1, 1);
            black_box(seal(&key, &mut h, black_box(&st), &mut buf).ok())
        })
    });
    g.bench_function("state_seal_open_decode", |b| {
        b.iter(|| {
            let mut h = Header::new(MessageKind::State, 42, 1, 1);
            let n = seal(&key, &mut h, black_box(&st), &mut buf).unwrap_or(0);
            let (_, p) = open(&key, black_box(&buf[..n])).unwrap_or((h, &[]));
            black_box(decode::<StateMsg>(p))
        })
    });

    let cm = command_msg();
    let mut h = Header::new(MessageKind::Command, 42, 1, 1);
    let n_cmd = seal(&key, &mut h, &cm, &mut buf).unwrap_or(0);
    println!("slave Command datagram: {n_cmd} bytes");
    g.bench_function("command_seal_open_decode", |b| {
        b.iter(|| {
            let mut h = Header::new(MessageKind::Command, 42, 1, 1);
            let n = seal(&key, &mut h, black_box(&cm), &mut buf).unwrap_or(0);
            let (_, p) = open(&key, black_box(&buf[..n])).unwrap_or((h, &[]));
            black_box(decode::<CommandMsg>(p))
        })
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
