//! The MAVLink execution adapter, I/O part: the agent's UDP socket to its vehicle (or to any
//! MAVLink peer). Everything MAVLink-specific that is not I/O is in [`crate::mavlink`].
//!
//! One [`Link`] per agent process. The agent loop calls [`Link::service`] once per turn: it
//! reads what the peer sent (within a budget: a flood is dropped and counted, never
//! followed) and sends whatever is due: a heartbeat every second, a velocity setpoint every
//! 50 ms carrying the newest commanded velocity. In vehicle mode ([`PoseSource::Mavlink`])
//! [`Link::observe`] replaces the world's pose by the vehicle's reported one and
//! [`Link::annotate`] forwards it (or the vehicle's loss) to the world in the command.

use std::net::{SocketAddr, UdpSocket};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use ipc_types::{AgentCommand, UavPose, command_flags};

use crate::mavlink::{self, Cadence, Endpoint, Inbound, NedPose, PoseSource, RxStats, UdpMode};

/// Datagrams decoded per [`Link::service`] call; more waiting are read and dropped (counted
/// as `flood_dropped`) up to [`FLOOD_DRAIN`], the rest left to the kernel.
/// 64 per call, at least 50 calls a second: over 3000 datagrams/s, far above what PX4 or
/// ArduPilot stream to a companion computer.
pub const RX_BUDGET: usize = 64;
/// Datagrams drained unread per call past the budget.
pub const FLOOD_DRAIN: usize = 1024;

/// The MAVLink options of `coordfield run` (passed on to every agent unchanged).
#[derive(Debug, Clone, clap::Args)]
pub struct MavlinkArgs {
    /// Stream every UAV's setpoints over MAVLink 2: `udpout:HOST:PORT` (UAV i sends to
    /// PORT + i) or `udpin:HOST:PORT` (UAV i listens on PORT + i). Implies real-time mode.
    #[arg(long, value_name = "ADDR")]
    pub mavlink: Option<String>,
    /// System id of UAV 0's vehicle; UAV i is `base + i` (its agent sends with the same id,
    /// component 191, and addresses component 1).
    #[arg(long, default_value_t = 1, value_name = "ID")]
    pub mavlink_sysid_base: u8,
    /// The fixed altitude (m) recorded in the setpoints (the vehicle holds its own: vz = 0).
    #[arg(long, default_value_t = 20.0, value_name = "M")]
    pub mavlink_altitude: f64,
    /// Where each UAV's pose comes from: the world's kinematics, or the MAVLink peer's
    /// LOCAL_POSITION_NED (needs --mavlink).
    #[arg(long, value_enum, default_value_t = PoseSource::World)]
    pub pose_source: PoseSource,
    /// Vehicle mode: seconds without LOCAL_POSITION_NED before the UAV is reported lost.
    #[arg(long, default_value_t = mavlink::DEFAULT_TELEMETRY_TIMEOUT_S, value_name = "S")]
    pub mavlink_timeout_s: f64,
}

impl Default for MavlinkArgs {
    /// No MAVLink (the defaults of the command line).
    fn default() -> Self {
        Self {
            mavlink: None,
            mavlink_sysid_base: 1,
            mavlink_altitude: 20.0,
            pose_source: PoseSource::World,
            mavlink_timeout_s: mavlink::DEFAULT_TELEMETRY_TIMEOUT_S,
        }
    }
}

impl MavlinkArgs {
    /// Check the flags for a fleet of `n` UAVs: a one-line reason naming the flag when wrong.
    pub fn validate(&self, n: usize) -> std::result::Result<(), String> {
        let Some(addr) = &self.mavlink else {
            return match self.pose_source {
                PoseSource::Mavlink => Err("--pose-source mavlink needs --mavlink".to_owned()),
                PoseSource::World => Ok(()),
            };
        };
        let last = n.saturating_sub(1) as u32;
        let ep = Endpoint::parse(addr).map_err(|e| format!("--mavlink: {e}"))?;
        ep.port_for(last).map_err(|e| format!("--mavlink: {e}"))?;
        mavlink::sysid_for(self.mavlink_sysid_base, last).map_err(|e| format!("--mavlink-sysid-base: {e}"))?;
        if !(self.mavlink_altitude.is_finite() && self.mavlink_altitude >= 0.0) {
            return Err(format!("--mavlink-altitude must be a non-negative number, got {}", self.mavlink_altitude));
        }
        if !(self.mavlink_timeout_s.is_finite() && self.mavlink_timeout_s > 0.0 && self.mavlink_timeout_s <= 3600.0) {
            return Err(format!("--mavlink-timeout-s must be within (0, 3600] s, got {}", self.mavlink_timeout_s));
        }
        Ok(())
    }

    /// The same options as agent command-line arguments (empty without `--mavlink`).
    pub fn to_args(&self) -> Vec<String> {
        let Some(addr) = &self.mavlink else { return Vec::new() };
        let source = match self.pose_source {
            PoseSource::World => "world",
            PoseSource::Mavlink => "mavlink",
        };
        [
            ("--mavlink", addr.clone()),
            ("--mavlink-sysid-base", self.mavlink_sysid_base.to_string()),
            ("--mavlink-altitude", self.mavlink_altitude.to_string()),
            ("--pose-source", source.to_owned()),
            ("--mavlink-timeout-s", self.mavlink_timeout_s.to_string()),
        ]
        .into_iter()
        .flat_map(|(k, v)| [k.to_owned(), v])
        .collect()
    }
}

/// Everything the link counted, written to `mavlink-<i>.json` when the agent ends.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct LinkStats {
    pub sysid: u8,
    pub heartbeats_sent: u64,
    pub setpoints_sent: u64,
    /// Sends the OS refused (no route, peer port closed): counted, retried at the next slot.
    pub send_errors: u64,
    /// Socket read errors other than "nothing to read".
    pub recv_errors: u64,
    /// 1 when the vehicle was reported lost (vehicle mode).
    pub vehicle_lost: u64,
    pub rx: RxStats,
}

impl LinkStats {
    /// Add `o`'s counts to these (the system id is kept).
    pub fn add(&mut self, o: &LinkStats) {
        self.heartbeats_sent += o.heartbeats_sent;
        self.setpoints_sent += o.setpoints_sent;
        self.send_errors += o.send_errors;
        self.recv_errors += o.recv_errors;
        self.vehicle_lost += o.vehicle_lost;
        self.rx.add(&o.rx);
    }
}

/// One agent's MAVLink link (see the module docs).
#[derive(Debug)]
pub struct Link {
    id: u32,
    sock: UdpSocket,
    mode: UdpMode,
    peer: Option<SocketAddr>,
    sysid: u8,
    altitude_m: f64,
    pose_source: PoseSource,
    timeout: Duration,
    clock: Instant,
    cadence: Cadence,
    seq: u8,
    origin: Option<[f64; 2]>,
    pose: Option<(NedPose, Instant)>,
    watch_from: Option<Instant>,
    stats: LinkStats,
    log: Option<csv::Writer<ipc_types::files::AtomicFile>>,
    stats_path: Option<PathBuf>,
    buf: Vec<u8>,
}

impl Link {
    /// Open UAV `id`'s socket. With `out`, every setpoint sent is logged to
    /// `out/mavlink-<id>.csv` and the counters land in `out/mavlink-<id>.json` at the end.
    pub fn open(args: &MavlinkArgs, id: u32, out: Option<&Path>) -> Result<Self> {
        let addr = args.mavlink.as_deref().context("--mavlink is not set")?;
        let ep = Endpoint::parse(addr).map_err(|e| anyhow::anyhow!("--mavlink: {e}"))?;
        let sysid = mavlink::sysid_for(args.mavlink_sysid_base, id).map_err(|e| anyhow::anyhow!("{e}"))?;
        let there = ep.addr_for(id).map_err(|e| anyhow::anyhow!("--mavlink: {e}"))?;
        let (sock, peer) = match ep.mode {
            UdpMode::Out => {
                let local: SocketAddr = if there.is_ipv4() { ([0, 0, 0, 0], 0).into() } else { ([0u16; 8], 0).into() };
                (UdpSocket::bind(local).context("cannot open a UDP socket")?, Some(there))
            }
            UdpMode::In => (UdpSocket::bind(there).with_context(|| format!("cannot bind UDP {there}"))?, None),
        };
        sock.set_nonblocking(true).context("cannot make the UDP socket non-blocking")?;
        let log = match out {
            Some(dir) => {
                let path = dir.join(format!("mavlink-{id}.csv"));
                let f = ipc_types::files::AtomicFile::create(&path, "MAVLink log")?;
                let mut w = csv::Writer::from_writer(f);
                w.write_record(["time_boot_ms", "sysid", "tick", "vx", "vy", "vn", "ve", "vd"])?;
                Some(w)
            }
            None => None,
        };
        let local = sock.local_addr().map(|a| a.to_string()).unwrap_or_default();
        eprintln!(
            "uav-agent {id}: MAVLink 2 on {local} ({} {there}), sysid {sysid}, component {}, pose from {:?}",
            match ep.mode {
                UdpMode::Out => "sending to",
                UdpMode::In => "listening as",
            },
            mavlink::COMPONENT_ID,
            args.pose_source
        );
        Ok(Self {
            id,
            sock,
            mode: ep.mode,
            peer,
            sysid,
            altitude_m: args.mavlink_altitude,
            pose_source: args.pose_source,
            timeout: Duration::from_secs_f64(args.mavlink_timeout_s),
            clock: Instant::now(),
            cadence: Cadence::new(),
            seq: 0,
            origin: None,
            pose: None,
            watch_from: None,
            stats: LinkStats { sysid, ..LinkStats::default() },
            log,
            stats_path: out.map(|d| d.join(format!("mavlink-{id}.json"))),
            buf: vec![0; 4096],
        })
    }

    /// The socket's local address (where the peer's replies arrive).
    pub fn local_addr(&self) -> Option<SocketAddr> {
        self.sock.local_addr().ok()
    }

    /// The counters so far.
    pub fn stats(&self) -> LinkStats {
        self.stats
    }

    /// One turn of the agent loop: read the peer (within the budget), then send what is due,
    /// with `command` (the newest commanded velocity and its tick; none yet = hover).
    pub fn service(&mut self, now: Instant, command: Option<(u64, [f64; 2])>) {
        self.receive(now);
        let now_s = now.saturating_duration_since(self.clock).as_secs_f64();
        let due = self.cadence.due(now_s);
        let Some(peer) = self.peer else { return };
        if due.heartbeat {
            self.send(peer, &mavlink::heartbeat());
            self.stats.heartbeats_sent += 1;
        }
        if due.setpoint {
            let vel = if self.is_lost(now) { [0.0; 2] } else { command.map_or([0.0; 2], |c| c.1) };
            let ms = (now_s * 1000.0) as u64 as u32;
            let msg = mavlink::setpoint(ms, self.sysid, vel, self.altitude_m);
            if self.send(peer, &msg) {
                self.stats.setpoints_sent += 1;
                if let Some(w) = self.log.as_mut() {
                    let [vn, ve, vd] = mavlink::map_to_ned_velocity(vel);
                    let tick = command.map_or(String::new(), |c| c.0.to_string());
                    let row = [ms.to_string(), self.sysid.to_string(), tick, vel[0].to_string(), vel[1].to_string()];
                    if let Err(e) = w.write_record(row.into_iter().chain([vn, ve, vd].map(|v| v.to_string()))) {
                        // Dropped unfinished: no log that looks complete is left.
                        eprintln!("uav-agent {}: cannot write {}: {e}", self.id, w.get_ref().path().display());
                        self.log = None;
                    }
                }
            }
        }
    }

    /// How long the agent may sleep before the next [`Link::service`] is due.
    pub fn wait_bound(&self, now: Instant) -> Duration {
        let now_s = now.saturating_duration_since(self.clock).as_secs_f64();
        Duration::from_secs_f64(self.cadence.until_due(now_s)).min(Duration::from_millis(20))
    }

    /// Vehicle mode: replace the world's pose of this UAV by the vehicle's. The first call
    /// places the vehicle's local origin at the UAV's pose in the world (its spawn point) and
    /// starts the telemetry watchdog.
    pub fn observe(&mut self, me: &mut UavPose, now: Instant) {
        if self.pose_source != PoseSource::Mavlink {
            return;
        }
        let origin = *self.origin.get_or_insert(me.pos);
        self.watch_from.get_or_insert(now);
        if let Some((p, _)) = self.pose.filter(|_| !self.is_lost(now)) {
            me.pos = mavlink::ned_to_map_position(origin, p.n, p.e);
            me.vel = mavlink::ned_to_map_velocity(p.vn, p.ve);
        }
    }

    /// Vehicle mode: carry the vehicle's pose (or its loss) to the world in `cmd`.
    pub fn annotate(&mut self, cmd: &mut AgentCommand, now: Instant) {
        if self.pose_source != PoseSource::Mavlink {
            return;
        }
        if self.is_lost(now) {
            if self.stats.vehicle_lost == 0 {
                eprintln!(
                    "uav-agent {}: no LOCAL_POSITION_NED from sysid {} for {:.1} s: vehicle lost",
                    self.id,
                    self.sysid,
                    self.timeout.as_secs_f64()
                );
            }
            self.stats.vehicle_lost = 1;
            cmd.flags |= command_flags::VEHICLE_LOST;
            return;
        }
        if let (Some((p, _)), Some(origin)) = (self.pose, self.origin) {
            cmd.flags |= command_flags::EXTERNAL_POSE;
            cmd.ext_pos = mavlink::ned_to_map_position(origin, p.n, p.e);
            cmd.ext_vel = mavlink::ned_to_map_velocity(p.vn, p.ve);
        }
    }

    /// True once this link reported its vehicle lost (vehicle mode; the loss is final).
    pub fn vehicle_reported_lost(&self) -> bool {
        self.stats.vehicle_lost != 0
    }

    /// Vehicle mode: no telemetry for longer than the timeout since the watchdog started.
    fn is_lost(&self, now: Instant) -> bool {
        if self.stats.vehicle_lost != 0 {
            return true;
        }
        let Some(start) = self.watch_from else { return false };
        let last = self.pose.map_or(start, |(_, at)| at.max(start));
        self.pose_source == PoseSource::Mavlink && now.saturating_duration_since(last) > self.timeout
    }

    fn send(&mut self, peer: SocketAddr, msg: &::mavlink::dialects::common::MavMessage) -> bool {
        let raw = mavlink::encode(self.sysid, self.seq, msg);
        self.seq = self.seq.wrapping_add(1);
        match self.sock.send_to(raw.raw_bytes(), peer) {
            Ok(_) => true,
            Err(_) => {
                self.stats.send_errors += 1;
                false
            }
        }
    }

    fn receive(&mut self, now: Instant) {
        let mut read = 0;
        while read < RX_BUDGET + FLOOD_DRAIN {
            let (len, from) = match self.sock.recv_from(&mut self.buf) {
                Ok(r) => r,
                Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => return,
                Err(e) if e.kind() == std::io::ErrorKind::ConnectionRefused => {
                    // An ICMP "port unreachable" for an earlier send: the peer is not there yet.
                    self.stats.recv_errors += 1;
                    read += 1;
                    continue;
                }
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
                Err(_) => {
                    self.stats.recv_errors += 1;
                    return;
                }
            };
            read += 1;
            if read > RX_BUDGET {
                self.stats.rx.flood_dropped += 1;
                continue;
            }
            let mut kept = false;
            let mut newest: Option<NedPose> = None;
            let bytes = &self.buf[..len.min(self.buf.len())];
            mavlink::decode_datagram(bytes, self.sysid, &mut self.stats.rx, |m| {
                kept = true;
                if let Inbound::Position(p) = m {
                    newest = Some(p);
                }
            });
            if kept && self.mode == UdpMode::In {
                self.peer = Some(from);
            }
            if let Some(p) = newest {
                self.pose = Some((p, now));
            }
        }
    }
}

impl Drop for Link {
    fn drop(&mut self) {
        if let Some(w) = self.log.take() {
            // Put in place only once whole (a full disk leaves no log that looks complete).
            let path = w.get_ref().path().to_path_buf();
            let placed = w
                .into_inner()
                .map_err(|e| e.into_error().to_string())
                .and_then(|f| f.commit().map_err(|e| e.to_string()));
            if let Err(e) = placed {
                eprintln!("uav-agent {}: cannot write {}: {e}", self.id, path.display());
            }
        }
        let s = self.stats;
        eprintln!(
            "uav-agent {}: MAVLink sent {} heartbeats, {} setpoints ({} send errors); received {} datagrams: \
             {} frames ok ({} positions, {} heartbeats), dropped {} malformed, {} unknown ids, {} wrong sysid, \
             {} bad values, {} flood",
            self.id,
            s.heartbeats_sent,
            s.setpoints_sent,
            s.send_errors,
            s.rx.datagrams,
            s.rx.frames_ok,
            s.rx.positions,
            s.rx.peer_heartbeats,
            s.rx.malformed,
            s.rx.unknown_message,
            s.rx.wrong_sysid,
            s.rx.bad_values,
            s.rx.flood_dropped
        );
        if let Some(path) = &self.stats_path
            && let Ok(text) = serde_json::to_string_pretty(&s)
            && let Err(e) = ipc_types::files::write_atomic(path, "link statistics", text.as_bytes())
        {
            eprintln!("uav-agent {}: {e}", self.id);
        }
    }
}

/// The counters of every agent's link in `out` (`mavlink-<i>.json`), summed, with the number
/// of links found: the `mavlink` object of the run summary.
pub fn collect_stats(out: &Path) -> serde_json::Value {
    let mut total = LinkStats::default();
    let mut links = 0u64;
    if let Ok(rd) = std::fs::read_dir(out) {
        for e in rd.flatten() {
            let name = e.file_name().to_string_lossy().into_owned();
            if !(name.starts_with("mavlink-") && name.ends_with(".json")) {
                continue;
            }
            let Ok(s) = ipc_types::files::read_text_capped(&e.path(), "link statistics", 1 << 20) else { continue };
            let Ok(s) = serde_json::from_str::<LinkStats>(&s) else { continue };
            links += 1;
            total.add(&s);
        }
    }
    let mut doc = serde_json::to_value(total).unwrap_or_default();
    if let Some(m) = doc.as_object_mut() {
        m.remove("sysid");
        m.insert("links".to_owned(), links.into());
        m.insert("vehicles_reported_lost".to_owned(), total.vehicle_lost.into());
        m.remove("vehicle_lost");
    }
    doc
}

#[cfg(test)]
mod tests {
    use super::*;
    use ::mavlink::Message as _;
    use ::mavlink::dialects::common::{LOCAL_POSITION_NED_DATA, MavMessage};

    /// A peer socket and a link of UAV `id` streaming to it, in `pose_source` mode; returns
    /// them with the link's address (learnt from its first datagram).
    fn pair(id: u32, pose_source: PoseSource) -> (UdpSocket, Link, SocketAddr) {
        let peer = UdpSocket::bind("127.0.0.1:0").expect("bind peer");
        let port = peer.local_addr().expect("addr").port() - id as u16;
        let args = MavlinkArgs {
            mavlink: Some(format!("udpout:127.0.0.1:{port}")),
            mavlink_sysid_base: 1,
            mavlink_altitude: 20.0,
            pose_source,
            mavlink_timeout_s: 3.0,
        };
        let mut sut = Link::open(&args, id, None).expect("open link");
        sut.service(Instant::now(), None);
        peer.set_read_timeout(Some(Duration::from_secs(5))).expect("timeout");
        let mut buf = [0u8; 512];
        let (_, from) = peer.recv_from(&mut buf).expect("the link sends at once");
        (peer, sut, from)
    }

    fn position(sysid: u8, n: f32, e: f32) -> Vec<u8> {
        let msg = MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
            time_boot_ms: 1,
            x: n,
            y: e,
            z: -20.0,
            vx: 0.5,
            vy: 0.0,
            vz: 0.0,
        });
        mavlink::encode(sysid, 0, &msg).raw_bytes().to_vec()
    }

    /// Call `service` until `done` holds (or give up after a few seconds: the test then fails
    /// on its own assertions).
    fn service_until(sut: &mut Link, done: impl Fn(&LinkStats) -> bool) {
        let until = Instant::now() + Duration::from_secs(5);
        while !done(&sut.stats()) && Instant::now() < until {
            sut.service(Instant::now(), Some((0, [1.0, 2.0])));
            std::thread::sleep(Duration::from_millis(2));
        }
    }

    #[test]
    fn garbage_unknown_ids_and_wrong_sysid_frames_on_the_socket_are_dropped_and_counted() {
        let (peer, mut sut, link_addr) = pair(2, PoseSource::Mavlink);
        let mut unknown = position(3, 1.0, 1.0);
        unknown[7..10].copy_from_slice(&[0xFF, 0xFF, 0x7F]);
        let datagrams: Vec<Vec<u8>> = vec![
            b"\x00\x01garbage that is not MAVLink".to_vec(),
            vec![0xFD; 40],
            unknown,
            position(9, 1.0, 1.0),  // another system
            position(3, 10.0, 4.0), // the vehicle of UAV 2 (sysid 1 + 2)
        ];
        for d in &datagrams {
            peer.send_to(d, link_addr).expect("send");
        }
        service_until(&mut sut, |s| s.rx.datagrams >= datagrams.len() as u64);
        let rx = sut.stats().rx;
        assert_eq!(rx.datagrams, 5);
        assert!(rx.malformed >= 2, "{rx:?}");
        assert_eq!((rx.unknown_message, rx.wrong_sysid, rx.positions), (1, 1, 1), "{rx:?}");
        let mut me = UavPose { pos: [100.0, 200.0], ..UavPose::EMPTY };
        sut.observe(&mut me, Instant::now());
        assert_eq!(me.pos, [104.0, 210.0], "origin (100, 200) + (east 4, north 10)");
        let mut cmd = AgentCommand::new(2, 0, [0.0; 2]);
        sut.annotate(&mut cmd, Instant::now());
        assert_eq!(cmd.flags, command_flags::EXTERNAL_POSE);
        assert_eq!((cmd.ext_pos, cmd.ext_vel), ([104.0, 210.0], [0.0, 0.5]));
    }

    #[test]
    fn a_listening_link_answers_its_vehicle_and_ignores_other_senders() {
        let port = UdpSocket::bind("127.0.0.1:0").and_then(|s| s.local_addr()).expect("free port").port();
        let args = MavlinkArgs {
            mavlink: Some(format!("udpin:127.0.0.1:{port}")),
            mavlink_sysid_base: 5,
            mavlink_altitude: 20.0,
            pose_source: PoseSource::World,
            mavlink_timeout_s: 3.0,
        };
        let mut sut = Link::open(&args, 0, None).expect("bind");
        let stranger = UdpSocket::bind("127.0.0.1:0").expect("bind");
        let vehicle = UdpSocket::bind("127.0.0.1:0").expect("bind");
        stranger.send_to(&position(9, 0.0, 0.0), ("127.0.0.1", port)).expect("send");
        stranger.send_to(b"junk", ("127.0.0.1", port)).expect("send");
        service_until(&mut sut, |s| s.rx.datagrams >= 2);
        assert_eq!(sut.stats().setpoints_sent, 0, "nobody to talk to yet");
        vehicle.send_to(&position(5, 0.0, 0.0), ("127.0.0.1", port)).expect("send");
        service_until(&mut sut, |s| s.setpoints_sent >= 2);
        vehicle.set_read_timeout(Some(Duration::from_secs(5))).expect("timeout");
        let mut buf = [0u8; 512];
        let (len, _) = vehicle.recv_from(&mut buf).expect("the link answers the vehicle");
        assert_eq!((buf[0], buf[5], buf[6]), (0xFD, 5, mavlink::COMPONENT_ID), "MAVLink 2 from sysid 5, comp 191");
        assert!(len > 10);
        stranger.set_nonblocking(true).expect("nonblocking");
        assert!(stranger.recv_from(&mut buf).is_err(), "nothing goes to a sender of foreign or bad frames");
    }

    #[test]
    fn a_flood_is_dropped_and_counted_and_the_link_recovers() {
        let (peer, mut sut, link_addr) = pair(0, PoseSource::Mavlink);
        let frame = position(1, 1.0, 1.0);
        for _ in 0..200 {
            peer.send_to(&frame, link_addr).expect("send");
        }
        std::thread::sleep(Duration::from_millis(50));
        sut.service(Instant::now(), None);
        let rx = sut.stats().rx;
        assert_eq!(rx.datagrams, RX_BUDGET as u64, "{rx:?}");
        assert!(rx.flood_dropped >= 1, "{rx:?}");
        peer.send_to(&position(1, 7.0, 3.0), link_addr).expect("send");
        service_until(&mut sut, |s| s.rx.positions > RX_BUDGET as u64);
        let mut me = UavPose { pos: [0.0, 0.0], ..UavPose::EMPTY };
        sut.observe(&mut me, Instant::now());
        assert_eq!(me.pos, [3.0, 7.0]);
    }

    #[test]
    fn setpoints_on_the_wire_carry_the_command_in_ned_and_a_vehicle_without_telemetry_is_lost() {
        let (peer, mut sut, _) = pair(0, PoseSource::Mavlink);
        let mut me = UavPose { pos: [50.0, 50.0], ..UavPose::EMPTY };
        let start = Instant::now();
        sut.observe(&mut me, start);
        let mut buf = [0u8; 512];
        let mut seen = None;
        let until = Instant::now() + Duration::from_secs(5);
        while seen.is_none() && Instant::now() < until {
            sut.service(Instant::now(), Some((7, [3.0, -1.0])));
            peer.set_nonblocking(true).expect("nonblocking");
            while let Ok((len, _)) = peer.recv_from(&mut buf) {
                let body = &buf[..len];
                if u32::from_le_bytes([body[7], body[8], body[9], 0]) == 84 {
                    let parsed = MavMessage::parse(::mavlink::MavlinkVersion::V2, 84, &body[10..len - 2]);
                    if let Ok(MavMessage::SET_POSITION_TARGET_LOCAL_NED(d)) = parsed
                        && d.vx != 0.0
                    {
                        seen = Some(d);
                    }
                }
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        let d = seen.expect("a setpoint with the command");
        assert_eq!((d.vx, d.vy, d.vz), (-1.0, 3.0, 0.0));
        assert_eq!(d.type_mask.bits(), mavlink::VELOCITY_ONLY_TYPE_MASK);
        let mut cmd = AgentCommand::new(0, 0, [0.0; 2]);
        sut.annotate(&mut cmd, start + Duration::from_secs(4));
        assert_eq!(cmd.flags, command_flags::VEHICLE_LOST, "no telemetry for longer than the 3 s timeout");
    }
}
