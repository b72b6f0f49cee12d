//! Shared pieces of the network tests: fake devices that enforce the HAL lifecycle and remember
//! what they were told, and a rig that steps a server and a client on one virtual clock.
#![allow(clippy::unwrap_used, clippy::expect_used, dead_code)]

use reprise_hal::lifecycle::Lifecycle;
use reprise_hal::net::{
    ClientConfig, DeviceServer, Key, NetLink, NetMaster, NetSlave, Roles, ServerConfig,
};
use reprise_hal::*;
use std::sync::atomic::{AtomicBool, Ordering};

/// Identity and lifecycle shared by both fakes (the HAL's [`Lifecycle`]).
#[derive(Debug)]
pub struct Life {
    pub info: DeviceInfo,
    pub state: Lifecycle,
}

impl Life {
    fn new(info: DeviceInfo) -> Self {
        Self {
            info,
            state: Lifecycle::new(),
        }
    }
}

macro_rules! fake_device {
    ($t:ty) => {
        impl Device for $t {
            type Error = DeviceError;
            fn info(&self) -> &DeviceInfo {
                &self.life.info
            }
            fn status(&self) -> DeviceStatus {
                self.life.state.status()
            }
            fn open(&mut self) -> Result<(), DeviceError> {
                self.life.state.open()
            }
            fn calibrate(&mut self) -> Result<(), DeviceError> {
                self.life.state.calibrate()
            }
            fn enable(&mut self) -> Result<(), DeviceError> {
                self.life.state.enable()
            }
            fn disable(&mut self) -> Result<(), DeviceError> {
                self.life.state.disable();
                Ok(())
            }
            fn close(&mut self) -> Result<(), DeviceError> {
                self.life.state.close();
                Ok(())
            }
        }
    };
}

/// A fake master: the hand is wherever `position_m` says.
pub struct FakeMaster {
    pub life: Life,
    pub time: SharedTime,
    pub seq: u64,
    pub position_m: Vec3,
    pub last_command: Option<MasterCommand>,
    pub commands: u64,
}

/// A fake slave: the arm is wherever `position_m` says.
pub struct FakeSlave {
    pub life: Life,
    pub time: SharedTime,
    pub seq: u64,
    pub position_m: Vec3,
    pub last_command: Option<SlaveCommand>,
    /// The command before `last_command`.
    pub previous_command: Option<SlaveCommand>,
    pub commands: u64,
}

impl FakeMaster {
    pub fn new(time: SharedTime) -> Self {
        Self {
            life: Life::new(DeviceInfo::phantom_omni("fake-omni", "fake")),
            time,
            seq: 0,
            position_m: Vec3::new(0.01, 0.02, 0.03),
            last_command: None,
            commands: 0,
        }
    }
}

impl FakeSlave {
    pub fn new(time: SharedTime) -> Self {
        Self {
            life: Life::new(DeviceInfo::phantom_premium_15a("fake-premium", "fake")),
            time,
            seq: 0,
            position_m: Vec3::new(0.05, -0.02, 0.01),
            last_command: None,
            previous_command: None,
            commands: 0,
        }
    }
}

fake_device!(FakeMaster);
fake_device!(FakeSlave);

impl Master for FakeMaster {
    fn read(&mut self) -> Result<MasterState, DeviceError> {
        if let Some(e) = self.life.state.read_refusal() {
            return Err(e);
        }
        self.seq += 1;
        Ok(MasterState {
            stamp: Stamp {
                device_time_ns: self.time.now_ns(),
                seq: self.seq,
            },
            position_m: self.position_m,
            force_n: self.last_command.map(|c| c.force_n).unwrap_or_default(),
            ..MasterState::default()
        })
    }
    fn command(&mut self, cmd: &MasterCommand) -> Result<(), DeviceError> {
        cmd.validate(&self.life.info)?;
        if let Some(e) = self.life.state.command_refusal() {
            return Err(e);
        }
        self.last_command = Some(*cmd);
        self.commands += 1;
        Ok(())
    }
}

impl Slave for FakeSlave {
    fn read(&mut self) -> Result<SlaveState, DeviceError> {
        if let Some(e) = self.life.state.read_refusal() {
            return Err(e);
        }
        self.seq += 1;
        Ok(SlaveState {
            stamp: Stamp {
                device_time_ns: self.time.now_ns(),
                seq: self.seq,
            },
            position_m: self.position_m,
            ..SlaveState::default()
        })
    }
    fn command(&mut self, cmd: &SlaveCommand) -> Result<(), DeviceError> {
        cmd.validate(&self.life.info)?;
        if let Some(e) = self.life.state.command_refusal() {
            return Err(e);
        }
        self.previous_command = self.last_command.replace(*cmd);
        self.commands += 1;
        // The arm reaches the setpoint by the next read.
        if let SlaveCommand::Impedance(c) = cmd {
            self.position_m = c.position_m;
        }
        Ok(())
    }
}

pub fn test_key() -> Key {
    Key::from_bytes(*b"reprise test key, not a secret!!")
}

pub type Server = DeviceServer<FakeMaster, FakeSlave>;

/// A server and a client of both devices on one virtual clock, stepped by hand.
pub struct Rig {
    pub vt: VirtualTime,
    pub server: Server,
    pub link: NetLink,
    pub master: NetMaster,
    pub slave: NetSlave,
}

/// Run `f` while another thread polls `server` (blocking client calls — handshake, lifecycle —
/// need the server to answer). Virtual time moves 100 µs per poll so delayed datagrams of an
/// impaired link come out. The poller stops even if `f` panics.
pub fn with_server_pumped<R>(server: &mut Server, vt: &VirtualTime, f: impl FnOnce() -> R) -> R {
    let stop = AtomicBool::new(false);
    std::thread::scope(|s| {
        s.spawn(|| {
            while !stop.load(Ordering::Acquire) {
                vt.advance_by(100_000);
                server.poll_once(vt.now_ns());
                std::thread::sleep(std::time::Duration::from_micros(200));
            }
        });
        let _guard = StopOnDrop(&stop);
        f()
    })
}

impl Rig {
    pub fn new(
        tune_server: impl FnOnce(&mut ServerConfig),
        tune_client: impl FnOnce(&mut ClientConfig),
    ) -> Self {
        let vt = VirtualTime::new();
        vt.advance_to(1_000_000_000);
        let mut scfg = ServerConfig::new(test_key());
        tune_server(&mut scfg);
        let mut server = Server::bind(
            scfg,
            Some(FakeMaster::new(vt.shared())),
            Some(FakeSlave::new(vt.shared())),
        )
        .unwrap();
        let mut ccfg = ClientConfig::new(server.local_addr(), test_key(), Roles::Both);
        tune_client(&mut ccfg);
        let (link, mut master, mut slave) = with_server_pumped(&mut server, &vt, || {
            let link = NetLink::connect_with_time(ccfg, vt.shared()).unwrap();
            let (mut m, mut s) = link.split().unwrap();
            m.start().unwrap();
            s.start().unwrap();
            (link, m, s)
        });
        // Consume the states sent while pumping.
        let _ = master.read();
        let _ = slave.read();
        Self {
            vt,
            server,
            link,
            master,
            slave,
        }
    }

    pub fn now(&self) -> u64 {
        self.vt.now_ns()
    }

    /// One 1 ms tick: time moves, the client reads and commands (if `command`), the server polls.
    pub fn tick(
        &mut self,
        command: Option<SlaveCommand>,
    ) -> Result<SlaveState, reprise_hal::net::NetError> {
        self.vt.advance_by(1_000_000);
        let r = self.slave.read();
        if let Some(c) = command {
            let _ = self.slave.command(&c);
        }
        self.server.poll_once(self.vt.now_ns());
        r
    }

    /// Run `f` with the server answering (see [`with_server_pumped`]).
    pub fn pumped<R>(&mut self, f: impl FnOnce(&mut NetMaster, &mut NetSlave) -> R) -> R {
        let (server, vt, m, s) = (
            &mut self.server,
            &self.vt,
            &mut self.master,
            &mut self.slave,
        );
        with_server_pumped(server, vt, || f(m, s))
    }
}

/// A slave command that tracks `p`.
pub fn track(p: Vec3) -> SlaveCommand {
    SlaveCommand::Impedance(ImpedanceCommand::hold(
        p,
        Vec3::repeat(200.0),
        Vec3::repeat(2.0),
    ))
}

/// A non-blocking UDP socket on loopback, any free port.
pub fn nonblocking_socket() -> std::net::UdpSocket {
    let s = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    s.set_nonblocking(true).unwrap();
    s
}

/// Forward client ⇄ server, keeping a copy of everything the client sent.
pub fn relay(
    client_side: &std::net::UdpSocket,
    server_side: &std::net::UdpSocket,
    server: std::net::SocketAddr,
    capture: &std::sync::Mutex<Vec<Vec<u8>>>,
    stop: &AtomicBool,
) {
    let mut client = None;
    let mut buf = [0u8; 2048];
    while !stop.load(Ordering::Acquire) {
        let mut idle = true;
        while let Ok((n, from)) = client_side.recv_from(&mut buf) {
            client = Some(from);
            capture.lock().unwrap().push(buf[..n].to_vec());
            let _ = server_side.send_to(&buf[..n], server);
            idle = false;
        }
        while let Ok((n, _)) = server_side.recv_from(&mut buf) {
            if let Some(c) = client {
                let _ = client_side.send_to(&buf[..n], c);
            }
            idle = false;
        }
        if idle {
            std::thread::sleep(std::time::Duration::from_micros(50));
        }
    }
}

/// Sets the flag when dropped (so a panicking test still stops the relay thread).
pub struct StopOnDrop<'a>(pub &'a AtomicBool);
impl Drop for StopOnDrop<'_> {
    fn drop(&mut self) {
        self.0.store(true, Ordering::Release);
    }
}
