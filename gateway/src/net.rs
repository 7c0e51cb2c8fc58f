//! **Where the network starts.** The only module of the project that uses Zenoh: a session
//! to the other hosts of a run, its key expressions, and the three things the gateways do
//! with it (put a frame, receive frames, answer or ask for the run's set-up).
//!
//! Key expressions of run `<run>` (the world's run id):
//!
//! | key | what | writer → readers |
//! |---|---|---|
//! | `cf/<run>/down` | downlink frames (`ipc_types::net`) | hub → every host |
//! | `cf/<run>/up/<host>` | uplink frames | host → hub |
//! | `cf/<run>/setup` | queryable: the run's set-up for a host's UAVs | hub answers hosts |
//!
//! Every frame is put reliably, with blocking congestion control (a frame is never dropped:
//! lockstep needs every one) and `express` (sent at once, not batched). Zenoh's own
//! scouting is off: hosts reach the hub at the endpoint they are given and nothing else, and
//! a lost link is noticed within the lease of [`LEASE_MS`].

use std::time::Duration;

use zenoh::Wait;
use zenoh::qos::CongestionControl;

/// Zenoh link lease (ms): a silent link is declared dead after it (4 keep-alives per lease).
pub const LEASE_MS: u64 = 1000;

/// What failed in the network layer.
#[derive(Debug, thiserror::Error)]
pub enum NetError {
    /// The endpoint is not a Zenoh endpoint this build can use (`tcp/HOST:PORT` or
    /// `udp/HOST:PORT`).
    #[error("endpoint {0:?} must look like tcp/HOST:PORT or udp/HOST:PORT")]
    BadEndpoint(String),
    /// The Zenoh configuration was refused (names the key).
    #[error("zenoh configuration {key}: {reason}")]
    Config { key: &'static str, reason: String },
    /// The session could not be opened (for `--listen`: the address is in use or not local).
    #[error("cannot open a zenoh session on {endpoint}: {reason}")]
    Open { endpoint: String, reason: String },
    /// A publisher, subscriber or queryable could not be declared.
    #[error("cannot declare {what} on {key}: {reason}")]
    Declare { what: &'static str, key: String, reason: String },
    /// A frame could not be put.
    #[error("cannot send on {key}: {reason}")]
    Put { key: String, reason: String },
}

/// Is `endpoint` one this build can listen on or connect to?
pub fn check_endpoint(endpoint: &str) -> Result<(), NetError> {
    let bad = || NetError::BadEndpoint(endpoint.to_owned());
    let (proto, addr) = endpoint.split_once('/').ok_or_else(bad)?;
    if !matches!(proto, "tcp" | "udp") {
        return Err(bad());
    }
    let (host, port) = addr.rsplit_once(':').ok_or_else(bad)?;
    if host.is_empty() || port.parse::<u16>().is_err() {
        return Err(bad());
    }
    Ok(())
}

/// The keys of run `run_id`.
#[derive(Debug, Clone)]
pub struct Keys {
    pub down: String,
    pub up_all: String,
    pub setup: String,
    run: String,
}

impl Keys {
    pub fn for_run(run_id: &str) -> Self {
        Self {
            down: format!("cf/{run_id}/down"),
            up_all: format!("cf/{run_id}/up/*"),
            setup: format!("cf/{run_id}/setup"),
            run: run_id.to_owned(),
        }
    }

    /// The uplink key of host `host`.
    pub fn up(&self, host: u32) -> String {
        format!("cf/{}/up/{host}", self.run)
    }
}

/// Which end of the run's network a session is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    /// The world's host: listens.
    Hub,
    /// An agents host: connects to the hub (and reconnects after a cut, forever).
    Host,
}

/// A Zenoh session of a run.
pub struct Session {
    inner: zenoh::Session,
}

impl core::fmt::Debug for Session {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Session").field("zid", &self.inner.zid()).finish()
    }
}

/// A Zenoh error as one line: without the source locations Zenoh appends (`… at /path.rs:61.`).
fn reason(e: impl core::fmt::Display) -> String {
    let text = e.to_string();
    let mut out = String::with_capacity(text.len());
    let mut rest = text.as_str();
    while let Some(at) = rest.find(" at /") {
        out.push_str(&rest[..at]);
        let after = &rest[at..];
        rest = match after.find(".rs:") {
            Some(rs) => {
                let tail = &after[rs + 4..];
                let digits = tail.find(|c: char| !c.is_ascii_digit()).unwrap_or(tail.len());
                tail[digits..].strip_prefix('.').unwrap_or(&tail[digits..])
            }
            None => "",
        };
    }
    out.push_str(rest);
    out.trim_end().to_owned()
}

fn set(config: &mut zenoh::Config, key: &'static str, value: &str) -> Result<(), NetError> {
    config.insert_json5(key, value).map_err(|e| NetError::Config { key, reason: reason(&e) })
}

impl Session {
    /// Open the hub's session listening on `endpoint`, or a host's session connecting to it.
    pub fn open(role: Role, endpoint: &str) -> Result<Self, NetError> {
        check_endpoint(endpoint)?;
        let mut config = zenoh::Config::default();
        set(&mut config, "mode", "\"peer\"")?;
        set(&mut config, "scouting/multicast/enabled", "false")?;
        set(&mut config, "scouting/gossip/enabled", "false")?;
        set(&mut config, "transport/link/tx/lease", &LEASE_MS.to_string())?;
        set(&mut config, "transport/link/tx/keep_alive", "4")?;
        let endpoints = serde_like_list(endpoint);
        match role {
            Role::Hub => {
                set(&mut config, "listen/endpoints", &endpoints)?;
                set(&mut config, "connect/endpoints", "[]")?;
            }
            Role::Host => {
                set(&mut config, "listen/endpoints", "[]")?;
                set(&mut config, "connect/endpoints", &endpoints)?;
                // Keep trying to reach the hub, at start and after a cut.
                set(&mut config, "connect/timeout_ms", "-1")?;
                set(&mut config, "connect/exit_on_failure", "false")?;
                set(
                    &mut config,
                    "connect/retry",
                    "{period_init_ms: 100, period_max_ms: 500, period_increase_factor: 2}",
                )?;
            }
        }
        let inner = zenoh::open(config)
            .wait()
            .map_err(|e| NetError::Open { endpoint: endpoint.to_owned(), reason: reason(&e) })?;
        Ok(Self { inner })
    }

    /// A publisher of frames on `key`.
    pub fn publisher(&self, key: &str) -> Result<Publisher, NetError> {
        let inner = self
            .inner
            .declare_publisher(key.to_owned())
            .congestion_control(CongestionControl::Block)
            .express(true)
            .wait()
            .map_err(|e| NetError::Declare { what: "a publisher", key: key.to_owned(), reason: reason(&e) })?;
        Ok(Publisher { inner, key: key.to_owned() })
    }

    /// A subscriber of the frames on `key` (a key expression: `*` matches one chunk).
    pub fn subscriber(&self, key: &str) -> Result<Subscriber, NetError> {
        let inner = self.inner.declare_subscriber(key.to_owned()).wait().map_err(|e| NetError::Declare {
            what: "a subscriber",
            key: key.to_owned(),
            reason: reason(&e),
        })?;
        Ok(Subscriber { inner })
    }

    /// Answer every query on `key` with `answer(query payload)`: `Ok` bytes as a reply,
    /// `Err` text as an error reply. The answer runs on a Zenoh thread.
    pub fn answer(
        &self,
        key: &str,
        answer: impl Fn(&[u8]) -> Result<Vec<u8>, String> + Send + Sync + 'static,
    ) -> Result<Answering, NetError> {
        let reply_key = key.to_owned();
        let inner = self
            .inner
            .declare_queryable(key.to_owned())
            .callback(move |query| {
                let asked = query.payload().map(|p| p.to_bytes().into_owned()).unwrap_or_default();
                let _ = match answer(&asked) {
                    Ok(bytes) => query.reply(reply_key.clone(), bytes).wait(),
                    Err(text) => query.reply_err(text).wait(),
                };
            })
            .wait()
            .map_err(|e| NetError::Declare { what: "a queryable", key: key.to_owned(), reason: reason(&e) })?;
        Ok(Answering { _inner: inner })
    }

    /// Ask `key` with `payload`: the first reply (`Ok` bytes, or `Err` with the answerer's
    /// error text), or `None` when nobody answered within `timeout`.
    pub fn ask(&self, key: &str, payload: &[u8], timeout: Duration) -> Option<Result<Vec<u8>, String>> {
        let replies = self.inner.get(key.to_owned()).payload(payload.to_vec()).timeout(timeout).wait().ok()?;
        let reply = replies.recv().ok()?;
        Some(match reply.into_result() {
            Ok(sample) => Ok(sample.payload().to_bytes().into_owned()),
            Err(e) => Err(String::from_utf8_lossy(&e.payload().to_bytes()).into_owned()),
        })
    }
}

/// `["endpoint"]` as JSON5.
fn serde_like_list(endpoint: &str) -> String {
    format!("[\"{}\"]", endpoint.replace(['"', '\\'], ""))
}

/// Puts frames on one key.
pub struct Publisher {
    inner: zenoh::pubsub::Publisher<'static>,
    key: String,
}

impl core::fmt::Debug for Publisher {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Publisher").field("key", &self.key).finish()
    }
}

impl Publisher {
    /// Put one frame (blocks while the link's queue is full).
    pub fn put(&self, frame: &[u8]) -> Result<(), NetError> {
        self.inner.put(frame.to_vec()).wait().map_err(|e| NetError::Put { key: self.key.clone(), reason: reason(&e) })
    }
}

/// Receives frames.
pub struct Subscriber {
    inner: zenoh::pubsub::Subscriber<zenoh::handlers::FifoChannelHandler<zenoh::sample::Sample>>,
}

impl core::fmt::Debug for Subscriber {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Subscriber").finish_non_exhaustive()
    }
}

/// One received frame: the key it came on, and its bytes.
#[derive(Debug)]
pub struct Received {
    pub key: String,
    pub bytes: Vec<u8>,
}

impl Subscriber {
    /// The next frame, waiting at most `timeout` (`None`: nothing came).
    pub fn recv_timeout(&self, timeout: Duration) -> Option<Received> {
        let sample = self.inner.recv_timeout(timeout).ok()??;
        Some(Received { key: sample.key_expr().as_str().to_owned(), bytes: sample.payload().to_bytes().into_owned() })
    }
}

/// Keeps a queryable declared.
pub struct Answering {
    _inner: zenoh::query::Queryable<()>,
}

impl core::fmt::Debug for Answering {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Answering").finish_non_exhaustive()
    }
}

/// The raw round trip, for `coordfield latency`: answer every ping on `cf/<run>/ping` with
/// the same bytes on `cf/<run>/pong` until `stop`.
pub fn echo(session: &Session, run_id: &str, stop: &std::sync::atomic::AtomicBool) -> Result<(), NetError> {
    let sub = session.subscriber(&format!("cf/{run_id}/ping"))?;
    let publisher = session.publisher(&format!("cf/{run_id}/pong"))?;
    while !stop.load(std::sync::atomic::Ordering::Relaxed) {
        if let Some(r) = sub.recv_timeout(Duration::from_millis(50)) {
            publisher.put(&r.bytes)?;
        }
    }
    Ok(())
}

/// Put `samples` pings of `bytes` bytes (after `warmup` unmeasured ones) on `cf/<run>/ping`,
/// each after the last one's pong came back; the round trips in ns. A ping unanswered for
/// `timeout` ends the measurement early.
pub fn ping(
    session: &Session,
    run_id: &str,
    warmup: u64,
    samples: u64,
    bytes: usize,
    timeout: Duration,
) -> Result<Vec<u64>, NetError> {
    let sub = session.subscriber(&format!("cf/{run_id}/pong"))?;
    let publisher = session.publisher(&format!("cf/{run_id}/ping"))?;
    let mut payload = vec![0u8; bytes.max(8)];
    let mut out = Vec::with_capacity(samples as usize);
    for i in 0..warmup + samples {
        payload[..8].copy_from_slice(&i.to_le_bytes());
        let t0 = std::time::Instant::now();
        publisher.put(&payload)?;
        loop {
            match sub.recv_timeout(timeout) {
                Some(r) if r.bytes.get(..8) == Some(&payload[..8]) => break,
                Some(_) => continue,
                None => return Ok(out),
            }
        }
        if i >= warmup {
            out.push(t0.elapsed().as_nanos() as u64);
        }
    }
    Ok(out)
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // tests may panic on purpose
mod tests {
    use super::*;

    #[test]
    fn a_zenoh_error_loses_its_source_locations() {
        let raw = "Can not create a new TCP listener bound to tcp/127.0.0.1:7463: [127.0.0.1:7463: Address \
                   already in use (os error 98) at /root/.cargo/registry/src/x/zenoh-link-tcp-1.10.2/src/tcp.rs:61.] \
                   at /root/.cargo/registry/src/x/zenoh-1.10.2/src/net/runtime/orchestrator.rs:1234.";
        assert_eq!(
            reason(raw),
            "Can not create a new TCP listener bound to tcp/127.0.0.1:7463: [127.0.0.1:7463: Address already in \
             use (os error 98)]"
        );
    }

    #[test]
    fn endpoints_other_than_tcp_or_udp_host_port_are_refused_by_name() {
        for ok in ["tcp/127.0.0.1:7447", "udp/10.0.0.1:1", "tcp/[::1]:9000", "tcp/hub.local:7447"] {
            assert!(check_endpoint(ok).is_ok(), "{ok}");
        }
        for bad in ["127.0.0.1:7447", "quic/1.2.3.4:5", "tcp/1.2.3.4", "tcp/:80", "tcp/h:99999", ""] {
            let sut = check_endpoint(bad).unwrap_err();
            assert!(sut.to_string().contains(&format!("{bad:?}")), "{sut}");
        }
    }

    #[test]
    fn a_frame_put_by_a_host_reaches_the_hub_and_a_query_is_answered() {
        let port = 17_000 + (std::process::id() % 20_000) as u16;
        let endpoint = format!("tcp/127.0.0.1:{port}");
        let hub = Session::open(Role::Hub, &endpoint).expect("hub");
        let keys = Keys::for_run("t1");
        let sub = hub.subscriber(&keys.up_all).expect("subscriber");
        let _answering = hub
            .answer(&keys.setup, |asked| if asked == b"0-3" { Ok(b"setup".to_vec()) } else { Err("no".into()) })
            .expect("queryable");
        let sut = Session::open(Role::Host, &endpoint).expect("host");
        let mut answer = None;
        for _ in 0..50 {
            answer = sut.ask(&keys.setup, b"0-3", Duration::from_millis(200));
            if answer.is_some() {
                break;
            }
        }
        assert_eq!(answer, Some(Ok(b"setup".to_vec())));
        assert_eq!(sut.ask(&keys.setup, b"9-9", Duration::from_secs(2)), Some(Err("no".to_owned())));
        let publisher = sut.publisher(&keys.up(4)).expect("publisher");
        publisher.put(b"frame").expect("put");
        let got = sub.recv_timeout(Duration::from_secs(5)).expect("a frame");
        assert_eq!((got.key.as_str(), got.bytes.as_slice()), ("cf/t1/up/4", &b"frame"[..]));
        let stop = std::sync::atomic::AtomicBool::new(false);
        std::thread::scope(|s| {
            s.spawn(|| echo(&hub, "t1", &stop));
            std::thread::sleep(Duration::from_millis(200));
            let rtts = ping(&sut, "t1", 20, 200, 256, Duration::from_secs(2)).expect("ping");
            stop.store(true, std::sync::atomic::Ordering::Relaxed);
            assert_eq!(rtts.len(), 200, "every ping came back");
            let mut sorted = rtts.clone();
            sorted.sort_unstable();
            eprintln!("zenoh loopback round trip p50 {} us", sorted[100] / 1000);
        });
    }
}
