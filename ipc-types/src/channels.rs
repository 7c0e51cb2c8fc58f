//! Opening a run's iceoryx2 services, with the limits of [`ServiceLimits`], in one place.
//!
//! Every process of a run calls [`RunConfig::new`] with the same run id: the iceoryx2 file
//! prefix (and so every shared-memory file) and every service name then belong to that run
//! alone, so two runs on one machine never see each other's files or messages.

use core::fmt::Debug;

use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::{event as event_factory, publish_subscribe as ps_factory};

use crate::{AgentCommand, AgentState, AssignmentMsg, ServiceLimits, ServiceNames, TaskSpecMsg, TickMsg};

/// The iceoryx2 service flavour every process uses (inter-process, single-threaded ports).
pub type Svc = ipc::Service;
/// A publisher of `T` in a run.
pub type Pub<T> = Publisher<Svc, T, ()>;
/// A subscriber of `T` in a run.
pub type Sub<T> = Subscriber<Svc, T, ()>;

/// Longest run id accepted: the file prefix must stay short (Unix socket path limit).
pub const MAX_RUN_ID_LEN: usize = 24;

/// What failed while setting up a run's IPC.
#[derive(Debug, thiserror::Error)]
pub enum ChannelError {
    /// The run id is empty, too long or has characters other than `[A-Za-z0-9_-]`.
    #[error("run id {0:?} must be 1 to 24 characters of [A-Za-z0-9_-]")]
    BadRunId(String),
    /// The iceoryx2 node could not be created.
    #[error("cannot create iceoryx2 node {name}: {reason}")]
    Node { name: String, reason: String },
    /// A service could not be opened or created (for example a peer built from another
    /// protocol version, whose payload type does not match).
    #[error("cannot open service {name}: {reason}")]
    Service { name: String, reason: String },
    /// A publisher, subscriber, notifier or listener could not be created.
    #[error("cannot create a {port} on {name}: {reason}")]
    Port { port: &'static str, name: String, reason: String },
}

/// The iceoryx2 configuration and names of one run.
#[derive(Debug, Clone)]
pub struct RunConfig {
    pub run_id: String,
    pub config: Config,
    pub names: ServiceNames,
    pub limits: ServiceLimits,
}

impl RunConfig {
    /// The configuration of run `run_id` for a swarm of `n_uavs`.
    pub fn new(run_id: &str, n_uavs: usize) -> Result<Self, ChannelError> {
        let ok = !run_id.is_empty()
            && run_id.len() <= MAX_RUN_ID_LEN
            && run_id.chars().all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-');
        if !ok {
            return Err(ChannelError::BadRunId(run_id.to_owned()));
        }
        let mut config = Config::default();
        let prefix = Self::file_prefix(run_id);
        config.global.prefix =
            FileName::new(prefix.as_bytes()).map_err(|_| ChannelError::BadRunId(run_id.to_owned()))?;
        Ok(Self {
            run_id: run_id.to_owned(),
            config,
            names: ServiceNames::for_run(run_id),
            limits: ServiceLimits::for_uavs(n_uavs),
        })
    }

    /// The prefix of every file this run creates under `/dev/shm` and `/tmp/iceoryx2`.
    pub fn file_prefix(run_id: &str) -> String {
        format!("cf_{run_id}_")
    }

    /// A node of this run named `name`. Signal handling stays with the process.
    pub fn node(&self, name: &str) -> Result<Node<Svc>, ChannelError> {
        let err = |e: &dyn Debug| ChannelError::Node { name: name.to_owned(), reason: format!("{e:?}") };
        let node_name = NodeName::new(name).map_err(|e| err(&e))?;
        NodeBuilder::new()
            .name(&node_name)
            .config(&self.config)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<Svc>()
            .map_err(|e| err(&e))
    }

    fn pubsub<T: Debug + ZeroCopySend>(
        &self,
        node: &Node<Svc>,
        name: &str,
        publishers: usize,
        subscribers: usize,
        buffer: usize,
        history: usize,
    ) -> Result<ps_factory::PortFactory<Svc, T, ()>, ChannelError> {
        let err = |e: &dyn Debug| ChannelError::Service { name: name.to_owned(), reason: format!("{e:?}") };
        let service_name = ServiceName::new(name).map_err(|e| err(&e))?;
        node.service_builder(&service_name)
            .publish_subscribe::<T>()
            .max_publishers(publishers)
            .max_subscribers(subscribers)
            .max_nodes(self.limits.max_nodes)
            .subscriber_max_buffer_size(buffer)
            .subscriber_max_borrowed_samples(1)
            .history_size(history)
            .enable_safe_overflow(true)
            .open_or_create()
            .map_err(|e| err(&e))
    }

    fn event(&self, node: &Node<Svc>, name: &str) -> Result<event_factory::PortFactory<Svc>, ChannelError> {
        let err = |e: &dyn Debug| ChannelError::Service { name: name.to_owned(), reason: format!("{e:?}") };
        let service_name = ServiceName::new(name).map_err(|e| err(&e))?;
        node.service_builder(&service_name)
            .event()
            .max_listeners(self.limits.event_peers)
            .max_notifiers(self.limits.event_peers)
            .max_nodes(self.limits.max_nodes)
            .open_or_create()
            .map_err(|e| err(&e))
    }

    /// The tick service (world → agents).
    pub fn tick(&self, node: &Node<Svc>) -> Result<ps_factory::PortFactory<Svc, TickMsg, ()>, ChannelError> {
        let l = &self.limits;
        self.pubsub(node, &self.names.tick, 2, l.tick_subscribers, l.tick_buffer, 0)
    }

    /// One shard of the agent-state service (its agents → every agent, world): agent `id`
    /// publishes on shard [`crate::state_shard_of`]`(id)`; readers subscribe to every shard.
    pub fn agent_state(
        &self,
        node: &Node<Svc>,
        shard: usize,
    ) -> Result<ps_factory::PortFactory<Svc, AgentState, ()>, ChannelError> {
        let l = &self.limits;
        let name = self.names.agent_state_shard(shard);
        self.pubsub(node, &name, l.shard_publishers, l.state_subscribers, l.state_buffer, 0)
    }

    /// A subscriber on every agent-state shard of a swarm of `n_uavs`.
    pub fn agent_state_subscribers(
        &self,
        node: &Node<Svc>,
        n_uavs: usize,
    ) -> Result<Vec<Sub<AgentState>>, ChannelError> {
        (0..crate::state_shards(n_uavs))
            .map(|shard| subscriber(&self.agent_state(node, shard)?, &self.names.agent_state_shard(shard)))
            .collect()
    }

    /// The agent-command service (each agent → world).
    pub fn agent_command(
        &self,
        node: &Node<Svc>,
    ) -> Result<ps_factory::PortFactory<Svc, AgentCommand, ()>, ChannelError> {
        let l = &self.limits;
        self.pubsub(node, &self.names.agent_command, l.agent_publishers, 4, l.command_buffer, 0)
    }

    /// The task-spec service (coordinator → world), with history for a late world.
    pub fn task_spec(&self, node: &Node<Svc>) -> Result<ps_factory::PortFactory<Svc, TaskSpecMsg, ()>, ChannelError> {
        let l = &self.limits;
        self.pubsub(node, &self.names.task_spec, 2, 4, l.spec_history, l.spec_history)
    }

    /// The assignment service (coordinator's planner → agents, world), centralized baselines.
    pub fn assignment(
        &self,
        node: &Node<Svc>,
    ) -> Result<ps_factory::PortFactory<Svc, AssignmentMsg, ()>, ChannelError> {
        let l = &self.limits;
        self.pubsub(node, &self.names.assignment, 2, l.tick_subscribers, l.tick_buffer + 2, 0)
    }

    /// The event that wakes agents when a tick is published.
    pub fn tick_event(&self, node: &Node<Svc>) -> Result<event_factory::PortFactory<Svc>, ChannelError> {
        self.event(node, &self.names.tick_event)
    }

    /// The event that wakes the world when a command is published.
    pub fn command_event(&self, node: &Node<Svc>) -> Result<event_factory::PortFactory<Svc>, ChannelError> {
        self.event(node, &self.names.command_event)
    }
}

/// Create a publisher on `factory`, naming the service in the error.
pub fn publisher<T: Debug + ZeroCopySend>(
    factory: &ps_factory::PortFactory<Svc, T, ()>,
    name: &str,
) -> Result<Pub<T>, ChannelError> {
    factory.publisher_builder().max_loaned_samples(2).create().map_err(|e| ChannelError::Port {
        port: "publisher",
        name: name.to_owned(),
        reason: format!("{e:?}"),
    })
}

/// Create a subscriber on `factory`, naming the service in the error.
pub fn subscriber<T: Debug + ZeroCopySend>(
    factory: &ps_factory::PortFactory<Svc, T, ()>,
    name: &str,
) -> Result<Sub<T>, ChannelError> {
    factory.subscriber_builder().create().map_err(|e| ChannelError::Port {
        port: "subscriber",
        name: name.to_owned(),
        reason: format!("{e:?}"),
    })
}

/// Create a notifier on `factory`.
pub fn notifier(factory: &event_factory::PortFactory<Svc>, name: &str) -> Result<Notifier<Svc>, ChannelError> {
    factory.notifier_builder().create().map_err(|e| ChannelError::Port {
        port: "notifier",
        name: name.to_owned(),
        reason: format!("{e:?}"),
    })
}

/// Create a listener on `factory`.
pub fn listener(factory: &event_factory::PortFactory<Svc>, name: &str) -> Result<Listener<Svc>, ChannelError> {
    factory.listener_builder().create().map_err(|e| ChannelError::Port {
        port: "listener",
        name: name.to_owned(),
        reason: format!("{e:?}"),
    })
}

/// Publish `value` by writing it straight into shared memory (no stack copy of big
/// payloads). Returns how many subscribers it reached.
pub fn send_with<T: Debug + ZeroCopySend>(
    publisher: &Pub<T>,
    fill: impl FnOnce(&mut core::mem::MaybeUninit<T>),
) -> Result<usize, String> {
    let mut sample = publisher.loan_uninit().map_err(|e| format!("{e:?}"))?;
    fill(sample.payload_mut());
    // SAFETY: every `fill` passed in this crate's users writes the whole value (they start
    // with `MaybeUninit::write` of a complete value).
    let sample = unsafe { sample.assume_init() };
    sample.send().map_err(|e| format!("{e:?}"))
}

/// Publish a small `Copy` value.
pub fn send_copy<T: Debug + ZeroCopySend + Copy>(publisher: &Pub<T>, value: T) -> Result<usize, String> {
    publisher.send_copy(value).map_err(|e| format!("{e:?}"))
}

/// Wall-clock nanoseconds since the Unix epoch, comparable across the processes of a run
/// (latency stamps only; the simulation never reads a clock).
pub fn wall_ns() -> u64 {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_nanos() as u64).unwrap_or(0)
}
