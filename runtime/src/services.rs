//! Every iceoryx2 service and node name of the live runtime, in one place, and the one
//! function per service that opens it with its quality-of-service settings (every
//! process opens a service through the same function, so their settings always agree).
//!
//! All names start with a *run id* ([`RunId`]): the supervisor makes a fresh one per
//! run and passes it to its stages, so two runs, or tests running in parallel, never
//! share a service. Layout (`<id>` is the run id):
//!
//! | service              | pattern        | payload                     | from -> to            |
//! |----------------------|----------------|-----------------------------|-----------------------|
//! | `<id>/state`         | publish/subscr | [`State`]                   | plant -> controller   |
//! | `<id>/state/ev`      | event          |                             | plant -> controller   |
//! | `<id>/nominal`       | publish/subscr | [`Nominal`]                 | controller -> filter  |
//! | `<id>/nominal/ev`    | event          |                             | controller -> filter  |
//! | `<id>/safe`          | publish/subscr | [`Safe`]                    | filter -> plant       |
//! | `<id>/safe/ev`       | event          |                             | filter -> plant       |
//! | `<id>/record`        | publish/subscr | [`Record`]                  | plant -> supervisor   |
//! | `<id>/record/ev`     | event          |                             | plant -> supervisor   |
//!
//! Nodes are named `<id>/<stage>` (`plant`, `controller`, `cbf`, `supervisor`,
//! `bench-a`, ...), so leftovers of a run can be found by name ([`leftovers`]).

use anyhow::{anyhow, bail, Context, Result};
use asmc_cbf::msg::{Nominal, Ping, Record, Safe, State};
pub use asmc_cbf::names::{suffix, RunId};
use iceoryx2::node::NodeView;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::event::PortFactory as EventFactory;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory as PubSubFactory;

/// The iceoryx2 service flavour of the runtime: inter-process, shared memory.
pub type Ipc = ipc::Service;

/// Queue depth of every subscriber on the control ring. The ring holds one message per
/// period in flight; a deeper queue only matters when a stage was paused, and then the
/// oldest messages are dropped (safe overflow) and show up as stale seqs.
pub const RING_BUFFER: usize = 8;

/// Queue depth of the supervisor's record subscriber: 4 s at 1 kHz, so a paused
/// supervisor loses nothing.
pub const RECORD_BUFFER: usize = 4096;

/// Up to this many publishers/subscribers per ring service: room for a restarted
/// stage while the dead one's ports are being cleaned, and for a HIL gateway.
const MAX_PORTS: usize = 4;

/// The iceoryx2 config of every node of the runtime: the host's (iceoryx2's lookup:
/// `config/iceoryx2.toml` in the working folder, then the user's and the system's),
/// without the dead-node cleanup that iceoryx2 runs inside node creation and
/// destruction. That cleanup opens every service a dead node used, and a service
/// half-created by a SIGKILLed process makes it wait forever; the runtime cleans dead
/// nodes itself, bounded (`live::supervisor::clean_dead_nodes`).
pub fn node_config() -> &'static Config {
    static CONFIG: std::sync::OnceLock<Config> = std::sync::OnceLock::new();
    CONFIG.get_or_init(|| {
        let mut c = Config::global_config().clone();
        c.global.node.cleanup_dead_nodes_on_creation = false;
        c.global.node.cleanup_dead_nodes_on_destruction = false;
        c
    })
}

/// Create a node named `<run>/<stage>`. Signal handling is left to the process (the
/// stages use `ctrlc`), so iceoryx2 installs no handlers of its own.
pub fn node(run: &RunId, stage: &str) -> Result<Node<Ipc>> {
    let name = run.node(stage);
    let node_name = NodeName::new(&name).map_err(|e| anyhow!("node name `{name}`: {e:?}"))?;
    NodeBuilder::new()
        .config(node_config())
        .name(&node_name)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<Ipc>()
        .with_context(|| format!("creating iceoryx2 node {name}"))
}

fn service_name(s: &str) -> Result<ServiceName> {
    ServiceName::new(s).map_err(|e| anyhow!("service name `{s}`: {e:?}"))
}

/// A publish/subscribe service plus the event service that wakes its subscribers.
pub struct Channel<T: std::fmt::Debug + ZeroCopySend + 'static> {
    pub name: String,
    pub data: PubSubFactory<Ipc, T, ()>,
    pub event: EventFactory<Ipc>,
}

fn channel<T: std::fmt::Debug + ZeroCopySend + 'static>(
    node: &Node<Ipc>,
    name: String,
    buffer: usize,
) -> Result<Channel<T>> {
    let data = node
        .service_builder(&service_name(&name)?)
        .publish_subscribe::<T>()
        .subscriber_max_buffer_size(buffer)
        .history_size(0)
        .enable_safe_overflow(true)
        .max_publishers(MAX_PORTS)
        .max_subscribers(MAX_PORTS)
        .max_nodes(2 * MAX_PORTS + 2)
        .open_or_create()
        .with_context(|| format!("opening iceoryx2 service {name}"))?;
    let ev_name = format!("{name}/{}", suffix::EVENT);
    let event = node
        .service_builder(&service_name(&ev_name)?)
        .event()
        .max_notifiers(MAX_PORTS)
        .max_listeners(MAX_PORTS)
        .max_nodes(2 * MAX_PORTS + 2)
        .open_or_create()
        .with_context(|| format!("opening iceoryx2 event service {ev_name}"))?;
    Ok(Channel { name, data, event })
}

impl<T: std::fmt::Debug + ZeroCopySend + Copy + 'static> Channel<T> {
    /// Sending end: a publisher and a notifier.
    pub fn sender(&self) -> Result<Sender<T>> {
        let publisher = self
            .data
            .publisher_builder()
            .max_loaned_samples(2)
            .backpressure_strategy(BackpressureStrategy::DiscardData)
            .create()
            .with_context(|| format!("creating a publisher on {}", self.name))?;
        let notifier = self
            .event
            .notifier_builder()
            .create()
            .with_context(|| format!("creating a notifier on {}", self.name))?;
        Ok(Sender {
            publisher,
            notifier,
        })
    }

    /// Receiving end: a subscriber and a listener.
    pub fn receiver(&self) -> Result<Receiver<T>> {
        let subscriber = self
            .data
            .subscriber_builder()
            .create()
            .with_context(|| format!("creating a subscriber on {}", self.name))?;
        let listener = self
            .event
            .listener_builder()
            .create()
            .with_context(|| format!("creating a listener on {}", self.name))?;
        Ok(Receiver {
            subscriber,
            listener,
        })
    }

    /// Publishers and subscribers currently on the data service.
    pub fn counts(&self) -> (usize, usize) {
        let d = self.data.dynamic_config();
        (d.number_of_publishers(), d.number_of_subscribers())
    }

    /// Notifiers and listeners currently on the event service.
    pub fn event_counts(&self) -> (usize, usize) {
        let d = self.event.dynamic_config();
        (d.number_of_notifiers(), d.number_of_listeners())
    }
}

/// Publisher + notifier of one channel.
pub struct Sender<T: std::fmt::Debug + ZeroCopySend + 'static> {
    publisher: Publisher<Ipc, T, ()>,
    notifier: Notifier<Ipc>,
}

impl<T: std::fmt::Debug + ZeroCopySend + Copy + 'static> Sender<T> {
    /// Copy `value` into a loaned shared-memory sample, send it and wake the
    /// receivers. Returns the number of subscribers that got it.
    pub fn send(&self, value: T) -> Result<usize> {
        let sample = self.publisher.loan_uninit().context("loaning a sample")?;
        let n = sample.write_payload(value).send().context("sending")?;
        self.notifier.notify().context("notifying")?;
        Ok(n)
    }

    /// Send without waking the receivers (they poll): for telemetry that must not
    /// compete with the control ring for a CPU.
    pub fn send_quiet(&self, value: T) -> Result<usize> {
        let sample = self.publisher.loan_uninit().context("loaning a sample")?;
        sample.write_payload(value).send().context("sending")
    }
}

/// Subscriber + listener of one channel.
pub struct Receiver<T: std::fmt::Debug + ZeroCopySend + 'static> {
    subscriber: Subscriber<Ipc, T, ()>,
    listener: Listener<Ipc>,
}

impl<T: std::fmt::Debug + ZeroCopySend + Copy + 'static> Receiver<T> {
    /// The listener's file descriptor, to wait on with `poll`.
    pub fn fd(&self) -> i32 {
        unsafe { self.listener.file_descriptor().native_handle() }
    }

    /// Consume pending wake-ups (without blocking) and take every queued message.
    pub fn drain(&self, out: &mut Vec<T>) -> Result<()> {
        self.listener
            .try_wait(|_| {})
            .map_err(|e| anyhow!("listener: {e:?}"))?;
        while let Some(s) = self.subscriber.receive().context("receiving")? {
            out.push(*s);
        }
        Ok(())
    }
}

/// Environment variable naming an iceoryx2 config file this process (and every stage
/// it starts) uses instead of iceoryx2's default lookup. A split run
/// (`runtime run --split`) gives the remote side its own [`write_domain_config`]: an own
/// root folder and file prefix, so it cannot see the host domain's shared memory.
pub const IOX2_CONFIG_ENV: &str = "ASMC_CBF_IOX2_CONFIG";

/// Load the iceoryx2 config named by [`IOX2_CONFIG_ENV`], when set. Call it first, before
/// any node is created (iceoryx2's global config is set once per process).
pub fn use_iceoryx2_config_from_env() -> Result<()> {
    let Ok(path) = std::env::var(IOX2_CONFIG_ENV) else {
        return Ok(());
    };
    let fp = iceoryx2::prelude::FilePath::new(path.as_bytes())
        .map_err(|e| anyhow!("{IOX2_CONFIG_ENV}={path}: not a file path ({e:?})"))?;
    Config::setup_global_config_from_file(&fp)
        .map_err(|e| anyhow!("{IOX2_CONFIG_ENV}={path}: loading the iceoryx2 config: {e:?}"))?;
    Ok(())
}

/// Write an iceoryx2 config file for an own domain named `domain` (`[A-Za-z0-9]`):
/// root folder `<tmp>/iceoryx2-<domain>/`, file prefix `iox2<domain>_`.
pub fn write_domain_config(path: &std::path::Path, domain: &str) -> Result<()> {
    if domain.is_empty() || !domain.bytes().all(|b| b.is_ascii_alphanumeric()) {
        bail!("iceoryx2 domain `{domain}` must be [A-Za-z0-9]+");
    }
    let root = std::env::temp_dir().join(format!("iceoryx2-{domain}/"));
    let text = format!(
        "# iceoryx2 config of an own domain (runtime run --split)\n[global]\nroot-path = \"{}/\"\nprefix = \"iox2{domain}_\"\n",
        root.display().to_string().trim_end_matches('/')
    );
    std::fs::write(path, text).with_context(|| format!("writing {}", path.display()))
}

/// `<run>/state`: plant -> controller.
pub fn state(node: &Node<Ipc>, run: &RunId) -> Result<Channel<State>> {
    channel(node, run.service(suffix::STATE), RING_BUFFER)
}

/// `<run>/nominal`: controller -> filter.
pub fn nominal(node: &Node<Ipc>, run: &RunId) -> Result<Channel<Nominal>> {
    channel(node, run.service(suffix::NOMINAL), RING_BUFFER)
}

/// `<run>/safe`: filter -> plant.
pub fn safe(node: &Node<Ipc>, run: &RunId) -> Result<Channel<Safe>> {
    channel(node, run.service(suffix::SAFE), RING_BUFFER)
}

/// `<run>/record`: plant -> supervisor.
pub fn record(node: &Node<Ipc>, run: &RunId) -> Result<Channel<Record>> {
    channel(node, run.service(suffix::RECORD), RECORD_BUFFER)
}

/// `<run>/bench/<hop>`: the bare benchmark ring.
pub fn bench(node: &Node<Ipc>, run: &RunId, hop: usize) -> Result<Channel<Ping>> {
    channel(
        node,
        run.service(&format!("{}/{hop}", suffix::BENCH)),
        RING_BUFFER,
    )
}

/// Remove the resources of every dead iceoryx2 node on this host (stages that were
/// SIGKILLed, runs that crashed). Returns (cleaned, failed).
pub fn cleanup_dead_nodes(node: &Node<Ipc>) -> (u64, u64) {
    let s = node.try_cleanup_dead_nodes();
    (s.cleanups, s.failed_cleanups)
}

/// Longest wait for a listing of the host's iceoryx2 services and nodes. A listing
/// takes milliseconds; iceoryx2 0.10's `Service::list` never returns when a service's
/// dynamic segment is 0 bytes (a process killed between creating the segment and
/// sizing it leaves one behind: it retries the mapping every 1 ms with no timeout).
pub const LIST_TIMEOUT_S: f64 = 5.0;

/// The shared-memory folder iceoryx2 uses on Linux (`shm_open`).
const SHM_DIR: &str = "/dev/shm";

/// The dynamic segments of iceoryx2 services on this host (files `<prefix>*.dynamic`
/// of `config`) that are 0 bytes long: each makes `Service::list` wait forever.
pub fn broken_segments(config: &Config) -> Vec<String> {
    let prefix = config.global.prefix.to_string();
    let Ok(dir) = std::fs::read_dir(SHM_DIR) else {
        return Vec::new();
    };
    let mut found: Vec<String> = dir
        .filter_map(|e| e.ok())
        .filter(|e| {
            let name = e.file_name().to_string_lossy().into_owned();
            name.starts_with(&prefix)
                && name.ends_with(".dynamic")
                && e.metadata().is_ok_and(|m| m.len() == 0)
        })
        .map(|e| e.path().display().to_string())
        .collect();
    found.sort();
    found
}

/// Call `list` with `config` on a thread of its own and wait at most
/// [`LIST_TIMEOUT_S`] for it. On a timeout the thread is left behind (it sleeps in
/// iceoryx2's 1 ms retry until the process exits) and the error names the broken
/// segments, if any are found.
pub fn bounded_listing<T: Send + 'static>(
    config: &Config,
    what: &str,
    list: impl FnOnce(&Config) -> Result<T> + Send + 'static,
) -> Result<T> {
    let cfg = config.clone();
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::Builder::new()
        .name("iox2-list".into())
        .spawn(move || {
            let _ = tx.send(list(&cfg));
        })
        .context("starting the listing thread")?;
    match rx.recv_timeout(std::time::Duration::from_secs_f64(LIST_TIMEOUT_S)) {
        Ok(r) => r,
        Err(_) => {
            let broken = broken_segments(config);
            let why = if broken.is_empty() {
                "no 0-byte segment was found; some iceoryx2 resource of the host is stuck"
                    .to_string()
            } else {
                format!(
                    "the dynamic segment of a service was left half-created (0 bytes) by a \
                     process killed while creating it, and iceoryx2 waits for it forever: {}; \
                     remove it (no iceoryx2 process needs it)",
                    broken.join(", ")
                )
            };
            Err(anyhow!(
                "{what}: iceoryx2 did not finish within {LIST_TIMEOUT_S} s: {why}"
            ))
        }
    }
}

/// Names of the services and nodes of `run` that still exist (a clean run leaves
/// none). Dead nodes count: their resources are still there. Bounded by
/// [`LIST_TIMEOUT_S`] ([`bounded_listing`]).
pub fn leftovers(run: &RunId) -> Result<Vec<String>> {
    leftovers_in(Config::global_config(), run)
}

/// [`leftovers`] under another iceoryx2 config.
pub fn leftovers_in(config: &Config, run: &RunId) -> Result<Vec<String>> {
    let prefix = format!("{}/", run.as_str());
    bounded_listing(
        config,
        "listing the iceoryx2 services and nodes",
        move |config| {
            let mut found = Vec::new();
            Ipc::list(config, |s| {
                let name = s.static_details.name().to_string();
                if name.starts_with(&prefix) {
                    found.push(format!("service {name}"));
                }
                CallbackProgression::Continue
            })
            .map_err(|e| anyhow!("listing iceoryx2 services: {e:?}"))?;
            Node::<Ipc>::list(config, |n| {
                let (state, details) = match &n {
                    NodeState::Alive(v) => ("alive", v.details().clone()),
                    NodeState::Dead(v) => ("dead", v.details().clone()),
                    _ => return CallbackProgression::Continue,
                };
                if let Some(d) = details {
                    let name = d.name().to_string();
                    if name.starts_with(&prefix) {
                        found.push(format!("{state} node {name}"));
                    }
                }
                CallbackProgression::Continue
            })
            .map_err(|e| anyhow!("listing iceoryx2 nodes: {e:?}"))?;
            Ok(found)
        },
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn run_ids_are_unique_and_valid() {
        let a = RunId::generate();
        std::thread::sleep(std::time::Duration::from_millis(1));
        let b = RunId::generate();
        assert_ne!(a, b);
        assert!(RunId::parse(a.as_str()).is_ok());
        assert_eq!(a.service("state"), format!("{a}/state"));
    }

    #[test]
    fn bad_run_ids_are_refused_with_the_rule() {
        for bad in ["", "a/b", "x y", &"z".repeat(65)] {
            let e = RunId::parse(bad).unwrap_err().to_string();
            assert!(e.contains("[A-Za-z0-9_-]"), "{e}");
        }
    }

    #[test]
    fn a_channel_carries_messages_and_leaves_nothing_behind() {
        let run = RunId::parse(&format!("svc-test-{}", std::process::id())).unwrap();
        {
            let node = node(&run, "t").unwrap();
            let ch = state(&node, &run).unwrap();
            let tx = ch.sender().unwrap();
            let rx = ch.receiver().unwrap();
            assert_eq!(ch.counts(), (1, 1));
            let m = State {
                seq: 7,
                x_m: 1.5,
                ..State::default()
            };
            assert_eq!(tx.send(m).unwrap(), 1);
            let mut got = Vec::new();
            rx.drain(&mut got).unwrap();
            assert_eq!(got, vec![m]);
            assert!(!leftovers(&run).unwrap().is_empty());
        }
        assert_eq!(leftovers(&run).unwrap(), Vec::<String>::new());
    }
}
