//! The MAVLink execution adapter, pure part: frames, ids, the type mask, the messages this
//! agent sends, and the decoding (with counting) of everything a MAVLink peer sends back.
//! No I/O here; the UDP socket lives in [`crate::mavlink_link`].
//!
//! **Frames.** The map is ENU-like: x east, y north (metres from the south-west corner).
//! MAVLink's `MAV_FRAME_LOCAL_NED` is north, east, down from the vehicle's local origin. So a
//! map velocity `(vx, vy)` is sent as `(vn, ve, vd) = (vy, vx, 0)`; a map position `(x, y)` at
//! altitude `h` is `(n, e, d) = (y − oy, x − ox, −h)` where `(ox, oy)` is the map position of
//! the vehicle's local origin (its home), and a reported `(n, e)` is the map point
//! `(ox + e, oy + n)`.
//!
//! **Ids.** UAV `i` is driven by a companion computer: system id `sysid_base + i` (default
//! 1 + i, the system id PX4 SITL instance `i` and ArduPilot `--auto-sysid` give vehicle `i`),
//! component id 191 (`MAV_COMP_ID_ONBOARD_COMPUTER`). Setpoints are addressed to
//! `target_system = sysid_base + i`, `target_component = 1` (`MAV_COMP_ID_AUTOPILOT1`).
//!
//! **Ports.** `udpout:HOST:PORT` sends UAV `i`'s stream to `HOST:PORT + i` (from an ephemeral
//! local port, where replies are read); `udpin:HOST:PORT` binds `HOST:PORT + i` and talks to
//! whoever last sent a valid frame from the vehicle's system id.
//!
//! **Framing.** MAVLink 2 only (the agent sends v2; incoming v1 frames count as malformed).

use std::net::{SocketAddr, ToSocketAddrs};

use mavlink::dialects::common::{
    HEARTBEAT_DATA, LOCAL_POSITION_NED_DATA, MavAutopilot, MavFrame, MavMessage, MavModeFlag, MavState, MavType,
    PositionTargetTypemask, SET_POSITION_TARGET_LOCAL_NED_DATA,
};
use mavlink::{MAVLinkV2MessageRaw, MavHeader, Message as _};

/// `MAV_COMP_ID_ONBOARD_COMPUTER`: the component id every agent sends with.
pub const COMPONENT_ID: u8 = 191;
/// `MAV_COMP_ID_AUTOPILOT1`: the component setpoints are addressed to.
pub const TARGET_COMPONENT: u8 = 1;
/// Heartbeat period (1 Hz).
pub const HEARTBEAT_PERIOD_S: f64 = 1.0;
/// Setpoint period (20 Hz: twice the 10 Hz the issue asks for, and well above the 2 Hz PX4
/// needs to enter and stay in OFFBOARD mode).
pub const SETPOINT_PERIOD_S: f64 = 0.05;
/// Default time without `LOCAL_POSITION_NED` after which a vehicle-mode UAV is reported lost.
pub const DEFAULT_TELEMETRY_TIMEOUT_S: f64 = 3.0;

/// Velocity-only control for `SET_POSITION_TARGET_LOCAL_NED`: ignore the position
/// (bits 0–2: 1 + 2 + 4), the acceleration (bits 6–8: 64 + 128 + 256), the yaw (bit 10: 1024)
/// and the yaw rate (bit 11: 2048); use vx, vy, vz (bits 3–5 clear). 0b0000_1101_1100_0111 =
/// **3527** = 0x0DC7 — the mask ArduPilot's GUIDED-mode documentation gives for velocity
/// control, and one PX4's offboard mode accepts.
pub const VELOCITY_ONLY_TYPE_MASK: u16 = 0x0DC7;

/// The type mask as the dialect's bit set.
pub fn velocity_only_mask() -> PositionTargetTypemask {
    PositionTargetTypemask::POSITION_TARGET_TYPEMASK_X_IGNORE
        | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_Y_IGNORE
        | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_Z_IGNORE
        | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_AX_IGNORE
        | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_AY_IGNORE
        | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_AZ_IGNORE
        | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_YAW_IGNORE
        | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE
}

/// A map-frame velocity `(vx east, vy north)` as NED `(vn, ve, vd)`, at fixed altitude.
pub fn map_to_ned_velocity(v: [f64; 2]) -> [f32; 3] {
    [v[1] as f32, v[0] as f32, 0.0]
}

/// A map position at altitude `alt_m`, relative to the vehicle's origin `origin`, as NED.
pub fn map_to_ned_position(origin: [f64; 2], p: [f64; 2], alt_m: f64) -> [f32; 3] {
    [(p[1] - origin[1]) as f32, (p[0] - origin[0]) as f32, (-alt_m) as f32]
}

/// A reported NED position `(n, e)` as a map point, given the vehicle's origin on the map.
pub fn ned_to_map_position(origin: [f64; 2], n: f64, e: f64) -> [f64; 2] {
    [origin[0] + e, origin[1] + n]
}

/// A reported NED velocity `(vn, ve)` as a map velocity.
pub fn ned_to_map_velocity(vn: f64, ve: f64) -> [f64; 2] {
    [ve, vn]
}

/// Where the UAV's pose comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum PoseSource {
    /// The world's kinematics (the MAVLink link only carries setpoints out).
    World,
    /// The MAVLink peer's `LOCAL_POSITION_NED` (a SITL or real vehicle closes the loop).
    Mavlink,
}

/// Who opens the UDP conversation.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum UdpMode {
    /// Send to a fixed address (`udpout:`), read replies on the local ephemeral port.
    Out,
    /// Listen on a fixed address (`udpin:`), talk to the last valid sender.
    In,
}

/// A parsed `--mavlink` address, before the per-UAV port offset.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Endpoint {
    pub mode: UdpMode,
    pub host: String,
    pub base_port: u16,
}

/// Why a `--mavlink` address or id scheme was rejected.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum EndpointError {
    /// Not `udpout:HOST:PORT` or `udpin:HOST:PORT`.
    #[error("{0:?} is not udpout:HOST:PORT or udpin:HOST:PORT")]
    Syntax(String),
    /// `PORT + i` does not fit in a port number.
    #[error("port {base} + UAV {index} is past 65535")]
    PortRange { base: u16, index: u32 },
    /// `sysid_base + i` is not a MAVLink system id (1 to 255).
    #[error("system id {base} + UAV {index} is outside 1..=255")]
    SysidRange { base: u32, index: u32 },
    /// The host does not resolve.
    #[error("host {0:?} does not resolve")]
    Resolve(String),
}

impl Endpoint {
    /// Parse `udpout:HOST:PORT` / `udpin:HOST:PORT`.
    pub fn parse(text: &str) -> Result<Self, EndpointError> {
        let bad = || EndpointError::Syntax(text.to_owned());
        let (mode, rest) = if let Some(r) = text.strip_prefix("udpout:") {
            (UdpMode::Out, r)
        } else if let Some(r) = text.strip_prefix("udpin:") {
            (UdpMode::In, r)
        } else {
            return Err(bad());
        };
        let (host, port) = rest.rsplit_once(':').ok_or_else(bad)?;
        let port: u16 = port.parse().map_err(|_| bad())?;
        if host.is_empty() || port == 0 {
            return Err(bad());
        }
        Ok(Self { mode, host: host.trim_matches(['[', ']']).to_owned(), base_port: port })
    }

    /// UAV `index`'s port: `base_port + index`.
    pub fn port_for(&self, index: u32) -> Result<u16, EndpointError> {
        u16::try_from(u32::from(self.base_port) + index)
            .map_err(|_| EndpointError::PortRange { base: self.base_port, index })
    }

    /// UAV `index`'s socket address (resolves the host).
    pub fn addr_for(&self, index: u32) -> Result<SocketAddr, EndpointError> {
        let port = self.port_for(index)?;
        (self.host.as_str(), port)
            .to_socket_addrs()
            .ok()
            .and_then(|mut a| a.next())
            .ok_or_else(|| EndpointError::Resolve(self.host.clone()))
    }
}

/// UAV `index`'s system id: `base + index`, when it is a valid id (1 to 255).
pub fn sysid_for(base: u8, index: u32) -> Result<u8, EndpointError> {
    u8::try_from(u32::from(base) + index)
        .ok()
        .filter(|s| *s >= 1)
        .ok_or(EndpointError::SysidRange { base: u32::from(base), index })
}

/// The heartbeat of an onboard companion computer that is not an autopilot:
/// `MAV_TYPE_ONBOARD_CONTROLLER`, `MAV_AUTOPILOT_INVALID`, no mode flags, `MAV_STATE_ACTIVE`.
pub fn heartbeat() -> MavMessage {
    MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        custom_mode: 0,
        mavtype: MavType::MAV_TYPE_ONBOARD_CONTROLLER,
        autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
        base_mode: MavModeFlag::empty(),
        system_status: MavState::MAV_STATE_ACTIVE,
        mavlink_version: 3,
    })
}

/// A velocity setpoint for `target_system` from a map-frame velocity, at altitude `alt_m`
/// (the z field carries `−alt_m` for the record; the mask makes the vehicle ignore it, and
/// `vd = 0` keeps the altitude it holds).
pub fn setpoint(time_boot_ms: u32, target_system: u8, vel_map: [f64; 2], alt_m: f64) -> MavMessage {
    let [vn, ve, vd] = map_to_ned_velocity(vel_map);
    MavMessage::SET_POSITION_TARGET_LOCAL_NED(SET_POSITION_TARGET_LOCAL_NED_DATA {
        time_boot_ms,
        x: 0.0,
        y: 0.0,
        z: (-alt_m) as f32,
        vx: vn,
        vy: ve,
        vz: vd,
        afx: 0.0,
        afy: 0.0,
        afz: 0.0,
        yaw: 0.0,
        yaw_rate: 0.0,
        type_mask: velocity_only_mask(),
        target_system,
        target_component: TARGET_COMPONENT,
        coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
    })
}

/// One MAVLink 2 frame of `msg`, ready for the wire.
pub fn encode(sysid: u8, sequence: u8, msg: &MavMessage) -> MAVLinkV2MessageRaw {
    let mut raw = MAVLinkV2MessageRaw::new();
    raw.serialize_message(MavHeader { system_id: u32::from(sysid), component_id: COMPONENT_ID, sequence }, msg);
    raw
}

/// What the link took from the peer, and what it dropped, by reason.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct RxStats {
    /// Datagrams read from the socket (and handed to the decoder).
    pub datagrams: u64,
    /// Valid frames from the vehicle's system id (of any known message).
    pub frames_ok: u64,
    /// `LOCAL_POSITION_NED` frames used as the vehicle's pose.
    pub positions: u64,
    /// `HEARTBEAT` frames from the vehicle.
    pub peer_heartbeats: u64,
    /// Valid frames of other messages from the vehicle (ignored).
    pub ignored_messages: u64,
    /// Dropped: garbage between frames, truncated frames, MAVLink 1 frames, unknown
    /// incompatibility flags, bad checksums, payloads the dialect rejects.
    pub malformed: u64,
    /// Dropped: message ids outside the common dialect (their checksum cannot be checked).
    pub unknown_message: u64,
    /// Dropped: valid frames from another system id than the vehicle's.
    pub wrong_sysid: u64,
    /// Dropped: `LOCAL_POSITION_NED` with a NaN or infinite value.
    pub bad_values: u64,
    /// Dropped unread: datagrams past the per-poll budget (a flood).
    pub flood_dropped: u64,
}

impl RxStats {
    /// Add `o`'s counts to these.
    pub fn add(&mut self, o: &RxStats) {
        self.datagrams += o.datagrams;
        self.frames_ok += o.frames_ok;
        self.positions += o.positions;
        self.peer_heartbeats += o.peer_heartbeats;
        self.ignored_messages += o.ignored_messages;
        self.malformed += o.malformed;
        self.unknown_message += o.unknown_message;
        self.wrong_sysid += o.wrong_sysid;
        self.bad_values += o.bad_values;
        self.flood_dropped += o.flood_dropped;
    }
}

/// A reported vehicle pose, local NED (m, m/s).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NedPose {
    pub time_boot_ms: u32,
    pub n: f64,
    pub e: f64,
    pub d: f64,
    pub vn: f64,
    pub ve: f64,
    pub vd: f64,
}

/// What a valid frame from the vehicle meant to the agent.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Inbound {
    Position(NedPose),
    Heartbeat,
    Other,
}

const STX_V2: u8 = 0xFD;
const V2_HEADER: usize = 10;
const V2_CHECKSUM: usize = 2;
const V2_SIGNATURE: usize = 13;
const IFLAG_SIGNED: u8 = 0x01;

/// Decode every frame of one datagram, keeping those from `vehicle_sysid` and counting every
/// drop in `stats`. Never panics, whatever the bytes; hands the frames kept to `keep`, in
/// order.
pub fn decode_datagram(bytes: &[u8], vehicle_sysid: u8, stats: &mut RxStats, mut keep: impl FnMut(Inbound)) {
    stats.datagrams += 1;
    let mut i = 0;
    let mut in_garbage = false;
    while i < bytes.len() {
        let b = bytes[i];
        if b != STX_V2 {
            // A MAVLink 1 frame or bytes that start no frame: one count per run of junk.
            if !in_garbage {
                stats.malformed += 1;
                in_garbage = true;
            }
            i += 1;
            continue;
        }
        in_garbage = false;
        let rest = &bytes[i..];
        if rest.len() < V2_HEADER + V2_CHECKSUM {
            stats.malformed += 1;
            return;
        }
        let len = usize::from(rest[1]);
        let incompat = rest[2];
        if incompat & !IFLAG_SIGNED != 0 {
            stats.malformed += 1;
            i += 1;
            in_garbage = true;
            continue;
        }
        let signature = if incompat & IFLAG_SIGNED != 0 { V2_SIGNATURE } else { 0 };
        let total = V2_HEADER + len + V2_CHECKSUM + signature;
        if rest.len() < total {
            stats.malformed += 1;
            return;
        }
        let sysid = rest[5];
        let msgid = u32::from_le_bytes([rest[7], rest[8], rest[9], 0]);
        if MavMessage::default_message_from_id(msgid).is_none() {
            stats.unknown_message += 1;
            i += total;
            continue;
        }
        let crc_at = V2_HEADER + len;
        let crc = u16::from_le_bytes([rest[crc_at], rest[crc_at + 1]]);
        if mavlink::calculate_crc(&rest[1..crc_at], MavMessage::extra_crc(msgid)) != crc {
            // Perhaps a 0xFD inside junk: resynchronise from the next byte.
            stats.malformed += 1;
            i += 1;
            in_garbage = true;
            continue;
        }
        i += total;
        if sysid != vehicle_sysid {
            stats.wrong_sysid += 1;
            continue;
        }
        let payload = &rest[V2_HEADER..crc_at];
        match MavMessage::parse(mavlink::MavlinkVersion::V2, msgid, payload) {
            Ok(MavMessage::LOCAL_POSITION_NED(p)) => match ned_pose(&p) {
                Some(pose) => {
                    stats.frames_ok += 1;
                    stats.positions += 1;
                    keep(Inbound::Position(pose));
                }
                None => stats.bad_values += 1,
            },
            Ok(MavMessage::HEARTBEAT(_)) => {
                stats.frames_ok += 1;
                stats.peer_heartbeats += 1;
                keep(Inbound::Heartbeat);
            }
            Ok(_) => {
                stats.frames_ok += 1;
                stats.ignored_messages += 1;
                keep(Inbound::Other);
            }
            Err(_) => stats.malformed += 1,
        }
    }
}

fn ned_pose(p: &LOCAL_POSITION_NED_DATA) -> Option<NedPose> {
    let v = [p.x, p.y, p.z, p.vx, p.vy, p.vz];
    v.iter().all(|x| x.is_finite()).then(|| NedPose {
        time_boot_ms: p.time_boot_ms,
        n: f64::from(p.x),
        e: f64::from(p.y),
        d: f64::from(p.z),
        vn: f64::from(p.vx),
        ve: f64::from(p.vy),
        vd: f64::from(p.vz),
    })
}

/// When the next heartbeat and setpoint are due (seconds on the link's own clock).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Cadence {
    pub next_heartbeat_s: f64,
    pub next_setpoint_s: f64,
}

/// What to send at time `now_s`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Due {
    pub heartbeat: bool,
    pub setpoint: bool,
}

impl Cadence {
    /// Both due at once.
    pub fn new() -> Self {
        Self { next_heartbeat_s: 0.0, next_setpoint_s: 0.0 }
    }

    /// What is due at `now_s`, advancing the schedule. A late caller gets one message, not a
    /// burst: the next slot is counted from the missed one, or from now when far behind.
    pub fn due(&mut self, now_s: f64) -> Due {
        fn take(next: &mut f64, now: f64, period: f64) -> bool {
            if now < *next {
                return false;
            }
            *next += period;
            if *next <= now {
                *next = now + period;
            }
            true
        }
        Due {
            heartbeat: take(&mut self.next_heartbeat_s, now_s, HEARTBEAT_PERIOD_S),
            setpoint: take(&mut self.next_setpoint_s, now_s, SETPOINT_PERIOD_S),
        }
    }

    /// Seconds from `now_s` until something is due (0 when overdue).
    pub fn until_due(&self, now_s: f64) -> f64 {
        (self.next_heartbeat_s.min(self.next_setpoint_s) - now_s).max(0.0)
    }
}

impl Default for Cadence {
    fn default() -> Self {
        Self::new()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame(sysid: u8, msg: &MavMessage) -> Vec<u8> {
        encode(sysid, 0, msg).raw_bytes().to_vec()
    }

    fn position(n: f32, e: f32) -> MavMessage {
        MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
            time_boot_ms: 7,
            x: n,
            y: e,
            z: -20.0,
            vx: 1.0,
            vy: 2.0,
            vz: 0.0,
        })
    }

    fn decode(bytes: &[u8], sysid: u8) -> (RxStats, Vec<Inbound>) {
        let mut stats = RxStats::default();
        let mut got = Vec::new();
        decode_datagram(bytes, sysid, &mut stats, |m| got.push(m));
        (stats, got)
    }

    #[test]
    fn the_velocity_only_mask_is_3527() {
        assert_eq!(velocity_only_mask().bits(), VELOCITY_ONLY_TYPE_MASK);
        assert_eq!(VELOCITY_ONLY_TYPE_MASK, 3527);
    }

    #[test]
    fn map_east_north_becomes_ned_north_east_down() {
        assert_eq!(map_to_ned_velocity([3.0, -4.0]), [-4.0, 3.0, 0.0]);
        assert_eq!(map_to_ned_position([100.0, 200.0], [110.0, 230.0], 25.0), [30.0, 10.0, -25.0]);
        assert_eq!(ned_to_map_position([100.0, 200.0], 30.0, 10.0), [110.0, 230.0]);
        assert_eq!(ned_to_map_velocity(-4.0, 3.0), [3.0, -4.0]);
    }

    #[test]
    fn a_setpoint_carries_the_converted_velocity_the_mask_and_the_frame() {
        let sut = setpoint(1234, 3, [2.5, -1.5], 30.0);
        let bytes = frame(3, &sut);
        let (stats, got) = decode(&bytes, 3);
        assert_eq!(stats.frames_ok, 1);
        assert_eq!(got, vec![Inbound::Other]);
        let MavMessage::SET_POSITION_TARGET_LOCAL_NED(d) = sut else { panic!("not a setpoint") };
        assert_eq!((d.vx, d.vy, d.vz, d.z), (-1.5, 2.5, 0.0, -30.0));
        assert_eq!(d.type_mask.bits(), 3527);
        assert_eq!(d.coordinate_frame, MavFrame::MAV_FRAME_LOCAL_NED);
        assert_eq!((d.target_system, d.target_component), (3, 1));
    }

    #[test]
    fn a_position_from_the_vehicle_is_kept() {
        let (stats, got) = decode(&frame(2, &position(5.0, 6.0)), 2);
        assert_eq!(stats.positions, 1);
        let Some(Inbound::Position(p)) = got.first().copied() else { panic!("no position: {got:?}") };
        assert_eq!((p.n, p.e, p.vn, p.ve), (5.0, 6.0, 1.0, 2.0));
    }

    #[test]
    fn a_frame_from_another_system_is_dropped_and_counted() {
        let (stats, got) = decode(&frame(9, &position(5.0, 6.0)), 2);
        assert!(got.is_empty());
        assert_eq!(stats.wrong_sysid, 1);
    }

    #[test]
    fn garbage_bad_checksums_and_truncation_are_dropped_and_counted() {
        let (stats, got) = decode(b"hello, this is not mavlink", 1);
        assert!(got.is_empty());
        assert_eq!(stats.malformed, 1);
        let mut bad_crc = frame(1, &position(1.0, 1.0));
        let last = bad_crc.len() - 1;
        bad_crc[last] ^= 0x55;
        let (stats, got) = decode(&bad_crc, 1);
        assert!(got.is_empty());
        assert!(stats.malformed >= 1);
        let good = frame(1, &position(1.0, 1.0));
        let (stats, got) = decode(&good[..good.len() - 3], 1);
        assert!(got.is_empty());
        assert_eq!(stats.malformed, 1);
        for len in 0..good.len() {
            let _ = decode(&good[..len], 1); // never panics
        }
    }

    #[test]
    fn an_unknown_message_id_is_dropped_and_the_next_frame_still_read() {
        let mut bytes = frame(1, &position(1.0, 1.0));
        bytes[7] = 0xFF; // msgid 0xFFxx..: not in the common dialect
        bytes[8] = 0xFF;
        bytes[9] = 0x7F;
        bytes.extend(frame(1, &heartbeat()));
        let (stats, got) = decode(&bytes, 1);
        assert_eq!(stats.unknown_message, 1);
        assert_eq!(got, vec![Inbound::Heartbeat]);
    }

    #[test]
    fn a_nan_position_is_dropped_and_counted() {
        let (stats, got) = decode(&frame(1, &position(f32::NAN, 1.0)), 1);
        assert!(got.is_empty());
        assert_eq!(stats.bad_values, 1);
    }

    #[test]
    fn junk_around_frames_does_not_hide_them() {
        let mut bytes = b"\x00\xfd\x01junk".to_vec();
        bytes.extend(frame(1, &heartbeat()));
        bytes.extend(b"\xfe\x09trailing");
        let (stats, got) = decode(&bytes, 1);
        assert_eq!(got, vec![Inbound::Heartbeat]);
        assert!(stats.malformed >= 2);
    }

    #[test]
    fn ports_and_system_ids_follow_the_uav_index() {
        let sut = Endpoint::parse("udpout:127.0.0.1:14550").expect("valid");
        assert_eq!(sut.mode, UdpMode::Out);
        assert_eq!(sut.port_for(3), Ok(14553));
        assert!(sut.port_for(60_000).is_err());
        assert_eq!(Endpoint::parse("udpin:0.0.0.0:14540").map(|e| e.mode), Ok(UdpMode::In));
        for bad in ["tcp:1.2.3.4:5", "udpout:127.0.0.1", "udpout::14550", "udpout:h:0", "udpout:h:99999"] {
            assert!(Endpoint::parse(bad).is_err(), "{bad}");
        }
        assert_eq!(sysid_for(1, 0), Ok(1));
        assert_eq!(sysid_for(1, 254), Ok(255));
        assert!(sysid_for(1, 255).is_err());
        assert!(sysid_for(0, 0).is_err());
    }

    #[test]
    fn the_cadence_sends_heartbeats_at_1_hz_and_setpoints_at_20_hz() {
        let mut sut = Cadence::new();
        let (mut hb, mut sp) = (0, 0);
        for k in 0..1000 {
            let due = sut.due(f64::from(k) * 0.01);
            hb += usize::from(due.heartbeat);
            sp += usize::from(due.setpoint);
        }
        assert_eq!(hb, 10);
        assert_eq!(sp, 200);
        let mut late = Cadence::new();
        let _ = late.due(0.0);
        assert!(late.due(5.0).setpoint);
        assert!(!late.due(5.001).setpoint, "a late caller gets no burst");
    }
}
