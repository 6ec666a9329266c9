//! `zenoh-bridge`: one side of a split run's Zenoh link (see the crate docs).
//!
//! - `zenoh-bridge --role host --stage controller --config C --run-id ID --listen EP`:
//!   started by `runtime run --split controller` as a stage of the host's ring.
//! - `zenoh-bridge --role remote --stage controller --run-id ID --connect EP --out DIR`:
//!   started by `runtime stage controller` on the remote side; writes the host's config
//!   as `DIR/config.toml` once the handshake passed, for the remote stage to load.

use anyhow::{anyhow, bail, Context, Result};
use asmc_cbf::bridge::{config_hash, BridgeConfig, TlsFiles};
use asmc_cbf::msg::{Nominal, Safe, State};
use asmc_cbf::names::RunId;
use asmc_cbf::Scenario;
use bridge::forward::{iox_to_zenoh, zenoh_to_iox, Departures, Open, Wire};
use bridge::link::{self, LinkSpec, Side};
use bridge::wire::{self, Hello, Welcome, WIRE_VERSION};
use bridge::{split_services, LINK_LOST_EXIT};
use runtime::live::{stop_flag, StageExit};
use runtime::services;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};
use zenoh::qos::{CongestionControl, Priority};
use zenoh::sample::SampleKind;
use zenoh::Wait;

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum Role {
    Host,
    Remote,
}

/// One side of a split run's Zenoh link.
#[derive(Debug, clap::Parser)]
#[command(name = "zenoh-bridge")]
struct Args {
    #[arg(long, value_enum)]
    role: Role,
    /// The stage that runs on the remote side: controller or cbf.
    #[arg(long)]
    stage: String,
    #[arg(long)]
    run_id: String,
    /// Host: the config as run (its hash and text go to the remote). Remote: the
    /// remote's own config, compared with the host's by hash (optional: without it the
    /// remote takes the host's).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Host: the endpoint to listen on (default: the config's `bridge.listen`).
    #[arg(long)]
    listen: Option<String>,
    /// Remote: the host bridge's endpoint, e.g. tcp/127.0.0.1:7447.
    #[arg(long)]
    connect: Option<String>,
    /// Remote: where to write the host's config (`config.toml`).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Remote: how long to try to reach the host and pass the handshake, s.
    #[arg(long, default_value_t = 10.0)]
    connect_timeout_s: f64,
    /// Remote: allow a plain tcp/ endpoint on a non-local address.
    #[arg(long)]
    insecure: bool,
    /// Remote, TLS: PEM files (the CA that signed the host's certificate, this
    /// peer's certificate and key).
    #[arg(long, requires_all = ["tls_cert", "tls_key"])]
    tls_root_ca: Option<String>,
    #[arg(long)]
    tls_cert: Option<String>,
    #[arg(long)]
    tls_key: Option<String>,
    /// Remote: Zenoh link lease, ms.
    #[arg(long, default_value_t = 1000)]
    lease_ms: u64,
    /// Tests only: speak this wire version in the handshake (a mismatched peer).
    #[arg(long, hide = true)]
    claim_wire_version: Option<u8>,
}

fn main() -> std::process::ExitCode {
    runtime::live::stage_main("zenoh-bridge", |a: Args| {
        let run = RunId::parse(&a.run_id)?;
        let (to_remote, _) = split_services(&a.stage)?;
        match (a.role, to_remote) {
            (Role::Host, "state") => host::<State, Nominal>(&a, &run),
            (Role::Host, _) => host::<Nominal, Safe>(&a, &run),
            (Role::Remote, "state") => remote::<State, Nominal>(&a, &run),
            (Role::Remote, _) => remote::<Nominal, Safe>(&a, &run),
        }
    })
}

/// The ring services of a message type.
trait Ring: Wire {
    const SUFFIX: &'static str;
    fn open() -> Open<Self>;
}
impl Ring for State {
    const SUFFIX: &'static str = asmc_cbf::names::suffix::STATE;
    fn open() -> Open<Self> {
        services::state
    }
}
impl Ring for Nominal {
    const SUFFIX: &'static str = asmc_cbf::names::suffix::NOMINAL;
    fn open() -> Open<Self> {
        services::nominal
    }
}
impl Ring for Safe {
    const SUFFIX: &'static str = asmc_cbf::names::suffix::SAFE;
    fn open() -> Open<Self> {
        services::safe
    }
}

fn hello_key(run: &RunId) -> String {
    run.service("bridge/hello")
}
fn alive_key(run: &RunId, side: &str) -> String {
    run.service(&format!("bridge/alive/{side}"))
}
/// The host's notice that the run ended (the remote answers it and ends with status
/// 0, where a lost link would end it with [`LINK_LOST_EXIT`] and a reconnect).
fn end_key(run: &RunId) -> String {
    run.service("bridge/end")
}

/// Longest the host waits for the remote to acknowledge the run's end.
const END_NOTICE_TIMEOUT: Duration = Duration::from_millis(500);

fn zerr(what: &str) -> impl FnOnce(zenoh::Error) -> anyhow::Error + '_ {
    move |e| anyhow!("{what}: {e}")
}

fn link_lost(message: String) -> anyhow::Error {
    StageExit {
        code: LINK_LOST_EXIT,
        message,
    }
    .into()
}

/// The two forwarding threads; they stop with `stop` and report their errors.
struct Forwarders {
    stop: Arc<AtomicBool>,
    threads: Vec<JoinHandle<Result<()>>>,
}

impl Forwarders {
    /// `Out` goes from this side's iceoryx2 to Zenoh, `In` the other way.
    fn start<Out: Ring, In: Ring>(
        session: &zenoh::Session,
        run: &RunId,
        departures: Option<Arc<Departures>>,
    ) -> Result<Forwarders> {
        let publisher = session
            .declare_publisher(run.service(Out::SUFFIX))
            .congestion_control(CongestionControl::Block)
            .priority(Priority::RealTime)
            .express(true)
            .wait()
            .map_err(zerr("declaring the Zenoh publisher"))?;
        let subscriber = session
            .declare_subscriber(run.service(In::SUFFIX))
            .wait()
            .map_err(zerr("declaring the Zenoh subscriber"))?;
        let stop = Arc::new(AtomicBool::new(false));
        let mut threads = Vec::new();
        {
            let (run, stop, d) = (run.clone(), stop.clone(), departures.clone());
            threads.push(std::thread::spawn(move || {
                iox_to_zenoh::<Out>(&run, "bridge-out", Out::open(), publisher, d, &stop)
            }));
        }
        {
            let (run, stop) = (run.clone(), stop.clone());
            threads.push(std::thread::spawn(move || {
                zenoh_to_iox::<In>(&run, "bridge-in", In::open(), subscriber, departures, &stop)
            }));
        }
        Ok(Forwarders { stop, threads })
    }

    /// A thread that ended (with its error, or `Ok` when stopped).
    fn ended(&mut self) -> Option<Result<()>> {
        let i = self.threads.iter().position(|t| t.is_finished())?;
        let t = self.threads.remove(i);
        Some(
            t.join()
                .unwrap_or_else(|_| Err(anyhow!("a forwarding thread panicked"))),
        )
    }

    fn stop(mut self) -> Result<()> {
        self.stop.store(true, Ordering::SeqCst);
        let mut first = Ok(());
        for t in self.threads.drain(..) {
            let r = t
                .join()
                .unwrap_or_else(|_| Err(anyhow!("a forwarding thread panicked")));
            if first.is_ok() {
                first = r;
            }
        }
        first
    }
}

/// Wait on `alive` (a liveliness subscriber) and the forwarders until stopped, the
/// host ends the run (`ended`, set by the remote's end-notice queryable), the peer's
/// token goes, or a thread fails.
fn serve(
    alive: &zenoh::pubsub::Subscriber<zenoh::handlers::FifoChannelHandler<zenoh::sample::Sample>>,
    mut fw: Forwarders,
    peer: &str,
    ended: &AtomicBool,
) -> Result<()> {
    let stop = stop_flag();
    let result = loop {
        if stop.load(Ordering::SeqCst) {
            break Ok(());
        }
        if ended.load(Ordering::SeqCst) {
            eprintln!("zenoh-bridge: the host ended the run");
            break Ok(());
        }
        if let Some(r) = fw.ended() {
            break r.and_then(|()| Err(anyhow!("a forwarding thread ended")));
        }
        match alive.recv_timeout(Duration::from_millis(20)) {
            // The host's end notice comes before its token goes (it waits for the
            // answer, then closes).
            Ok(Some(s)) if s.kind() == SampleKind::Delete && ended.load(Ordering::SeqCst) => {
                eprintln!("zenoh-bridge: the host ended the run");
                break Ok(());
            }
            Ok(Some(s)) if s.kind() == SampleKind::Delete => {
                break Err(link_lost(format!(
                    "link lost: the {peer} went away (its process ended, or the link was \
                     silent for the lease)"
                )))
            }
            Ok(_) => {}
            Err(e) => break Err(anyhow!("liveliness subscriber: {e}")),
        }
    };
    let stopped = fw.stop();
    result.and(stopped)
}

fn host<Out: Ring, In: Ring>(a: &Args, run: &RunId) -> Result<()> {
    let cfg = a
        .config
        .as_ref()
        .ok_or_else(|| anyhow!("--role host needs --config"))?;
    let s = Scenario::load(cfg)?;
    let text = s.to_toml();
    let hash = config_hash(&text);
    let b: BridgeConfig = s.bridge();
    let endpoint = a.listen.clone().unwrap_or(b.listen.clone());
    let timeout = Duration::from_secs_f64(s.live().connect_timeout_s);
    let session = link::open(&LinkSpec {
        side: Side::Listen,
        endpoint: endpoint.clone(),
        insecure: b.insecure,
        tls: b.tls.clone(),
        lease_ms: b.lease_ms,
        timeout,
    })?;
    eprintln!("zenoh-bridge: host of run {run}, listening on {endpoint}");
    let _token = session
        .liveliness()
        .declare_token(alive_key(run, "host"))
        .wait()
        .map_err(zerr("declaring the host's liveliness token"))?;
    let alive = session
        .liveliness()
        .declare_subscriber(alive_key(run, "remote"))
        .history(true)
        .wait()
        .map_err(zerr("subscribing to the remote's liveliness"))?;
    let refused: Arc<Mutex<Option<String>>> = Arc::default();
    let stage = a.stage.clone();
    let welcome = wire::encode(&Welcome {
        config_toml: text,
        config_hash: hash,
    });
    let r2 = refused.clone();
    let _hello = session
        .declare_queryable(hello_key(run))
        .callback(move |q| {
            let verdict = match q.payload().map(|p| wire::decode::<Hello>(&p.to_bytes())) {
                None => Err("the hello carried no payload".to_string()),
                Some(Err(e)) => Err(format!("refused: {e}")),
                Some(Ok(h)) if h.stage != stage => Err(format!(
                    "refused: this run expects a remote {stage} stage, the peer runs {}",
                    h.stage
                )),
                Some(Ok(Hello {
                    config_hash: Some(x),
                    ..
                })) if x != hash => Err(format!(
                    "refused: the remote stage was built from another config (hash \
                     {x:016x}, the host's config as run {hash:016x}); start it without \
                     --config to take the host's"
                )),
                Some(Ok(_)) => Ok(()),
            };
            let _ = match verdict {
                Ok(()) => q.reply(q.key_expr().clone(), welcome.clone()).wait(),
                Err(m) => {
                    eprintln!("zenoh-bridge: a remote was {m}");
                    if let Ok(mut r) = r2.lock() {
                        *r = Some(m.clone());
                    }
                    q.reply_err(m.into_bytes()).wait()
                }
            };
        })
        .wait()
        .map_err(zerr("declaring the handshake queryable"))?;
    // The remote declares its token once its stage is connected in its own domain.
    let deadline = Instant::now() + timeout;
    let stop = stop_flag();
    loop {
        if stop.load(Ordering::SeqCst) {
            return Ok(());
        }
        let left = deadline.saturating_duration_since(Instant::now());
        if left.is_zero() {
            let last = refused.lock().ok().and_then(|r| r.clone());
            bail!(
                "no remote {} stage connected within live.connect_timeout_s = {} s on {endpoint} \
                 (start it there with `runtime stage {} --connect {endpoint} --run-id {run}`){}",
                a.stage,
                s.live().connect_timeout_s,
                a.stage,
                last.map_or(String::new(), |m| format!("; the last peer was {m}"))
            );
        }
        match alive.recv_timeout(left.min(Duration::from_millis(50))) {
            Ok(Some(x)) if x.kind() == SampleKind::Put => break,
            Ok(_) => {}
            Err(e) => bail!("liveliness subscriber: {e}"),
        }
    }
    eprintln!(
        "zenoh-bridge: the remote {} stage is up; forwarding",
        a.stage
    );
    let fw = Forwarders::start::<Out, In>(&session, run, Some(Arc::new(Departures::default())))?;
    let never = AtomicBool::new(false);
    let r = serve(&alive, fw, &format!("remote {} stage", a.stage), &never);
    if r.is_ok() {
        // Stopped by the supervisor: the run is over.
        announce_end(&session, run);
    }
    close_bounded(session, (_token, alive, _hello));
    r
}

/// Longest a bridge waits for its Zenoh session to close before it exits anyway.
const CLOSE_TIMEOUT: Duration = Duration::from_millis(500);

/// Undeclare `declared` and close `session`, waiting at most [`CLOSE_TIMEOUT`]. After
/// a link went silent, Zenoh's close on the connecting side waited for ever (seen in
/// `tests/split.rs`, blocking the link: the remote bridge had seen its link lost and
/// hung in `close`), and the process must end to report the loss; exiting releases
/// the sockets in any case.
fn close_bounded<T: Send + 'static>(session: zenoh::Session, declared: T) {
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        drop(declared);
        let _ = session.close().wait();
        let _ = tx.send(());
    });
    if rx.recv_timeout(CLOSE_TIMEOUT).is_err() {
        eprintln!(
            "zenoh-bridge: the Zenoh session did not close within {} ms; exiting without it",
            CLOSE_TIMEOUT.as_millis()
        );
    }
}

/// Tell the remote that the run ended, so that it ends instead of reconnecting;
/// bounded by [`END_NOTICE_TIMEOUT`] (a remote that is gone answers nothing).
fn announce_end(session: &zenoh::Session, run: &RunId) {
    if let Ok(replies) = session.get(end_key(run)).timeout(END_NOTICE_TIMEOUT).wait() {
        while replies.recv().is_ok() {}
    }
}

fn remote<In: Ring, Out: Ring>(a: &Args, run: &RunId) -> Result<()> {
    let endpoint = a
        .connect
        .clone()
        .ok_or_else(|| anyhow!("--role remote needs --connect tcp/HOST:PORT"))?;
    let out_dir = a
        .out
        .clone()
        .ok_or_else(|| anyhow!("--role remote needs --out DIR"))?;
    if !(a.connect_timeout_s > 0.0 && a.connect_timeout_s <= 600.0) {
        bail!(
            "--connect-timeout-s must be in (0, 600], got {}",
            a.connect_timeout_s
        );
    }
    let own_hash = match &a.config {
        Some(p) => Some(config_hash(&Scenario::load(p)?.to_toml())),
        None => None,
    };
    let timeout = Duration::from_secs_f64(a.connect_timeout_s);
    let deadline = Instant::now() + timeout;
    let tls = match (&a.tls_root_ca, &a.tls_cert, &a.tls_key) {
        (Some(r), Some(c), Some(k)) => Some(TlsFiles {
            root_ca: r.clone(),
            cert: c.clone(),
            key: k.clone(),
        }),
        _ => None,
    };
    let session = link::open(&LinkSpec {
        side: Side::Connect,
        endpoint: endpoint.clone(),
        insecure: a.insecure,
        tls,
        lease_ms: a.lease_ms,
        timeout,
    })?;
    let hello = Hello {
        stage: a.stage.clone(),
        config_hash: own_hash,
    };
    let hello = wire::encode_as(a.claim_wire_version.unwrap_or(WIRE_VERSION), &hello);
    let welcome = handshake(&session, run, &hello, deadline, &endpoint)?;
    std::fs::create_dir_all(&out_dir).with_context(|| format!("creating {}", out_dir.display()))?;
    let cfg_path = out_dir.join("config.toml");
    let host_alive = session
        .liveliness()
        .declare_subscriber(alive_key(run, "host"))
        .history(true)
        .wait()
        .map_err(zerr("subscribing to the host's liveliness"))?;
    let fw = Forwarders::start::<Out, In>(&session, run, None)?;
    // The stage may start now: it loads this file (written last, whole).
    let tmp = out_dir.join("config.toml.part");
    std::fs::write(&tmp, &welcome.config_toml)
        .and_then(|()| std::fs::rename(&tmp, &cfg_path))
        .with_context(|| format!("writing {}", cfg_path.display()))?;
    eprintln!(
        "zenoh-bridge: remote {} of run {run}: handshake passed with {endpoint} (config {:016x}); \
         waiting for the local stage",
        a.stage, welcome.config_hash
    );
    wait_for_local_stage::<In, Out>(run, &a.stage, deadline + timeout)?;
    let ended = Arc::new(AtomicBool::new(false));
    let e2 = ended.clone();
    let _end = session
        .declare_queryable(end_key(run))
        .callback(move |q| {
            e2.store(true, Ordering::SeqCst);
            let _ = q.reply(q.key_expr().clone(), Vec::<u8>::new()).wait();
        })
        .wait()
        .map_err(zerr("declaring the end-notice queryable"))?;
    let _token = session
        .liveliness()
        .declare_token(alive_key(run, "remote"))
        .wait()
        .map_err(zerr("declaring the remote's liveliness token"))?;
    eprintln!(
        "zenoh-bridge: the local {} stage is connected; forwarding",
        a.stage
    );
    let r = serve(&host_alive, fw, "host", &ended);
    close_bounded(session, (_end, _token, host_alive));
    r
}

/// Ask the host's bridge for the run (retrying until `deadline`: its queryable may not
/// have reached this peer yet); its refusal is the error.
fn handshake(
    session: &zenoh::Session,
    run: &RunId,
    hello: &[u8],
    deadline: Instant,
    endpoint: &str,
) -> Result<Welcome> {
    loop {
        let left = deadline.saturating_duration_since(Instant::now());
        if left.is_zero() {
            bail!(
                "no host bridge of run {run} answered at {endpoint} within the connect timeout \
                 (is the run id right?)"
            );
        }
        let replies = session
            .get(hello_key(run))
            .payload(hello.to_vec())
            .timeout(left.min(Duration::from_millis(500)))
            .wait()
            .map_err(zerr("the handshake query"))?;
        while let Ok(reply) = replies.recv() {
            match reply.result() {
                Ok(sample) => {
                    return wire::decode::<Welcome>(&sample.payload().to_bytes())
                        .context("the host's answer to the handshake");
                }
                Err(e) => {
                    let why = String::from_utf8_lossy(&e.payload().to_bytes()).to_string();
                    if why.starts_with("refused") || why.contains("payload") {
                        bail!("the host bridge at {endpoint} {why}");
                    }
                    // A timeout without an answer: try again.
                }
            }
        }
        std::thread::sleep(Duration::from_millis(100));
    }
}

/// Wait until the local stage's ports are there: a subscriber on the input and a
/// publisher on the output (the bridge has the opposite ends).
fn wait_for_local_stage<In: Ring, Out: Ring>(
    run: &RunId,
    stage: &str,
    deadline: Instant,
) -> Result<()> {
    let node = services::node(run, "bridge-watch")?;
    let input = (In::open())(&node, run)?;
    let output = (Out::open())(&node, run)?;
    let stop = stop_flag();
    loop {
        if input.counts().1 >= 1 && output.counts().0 >= 1 {
            return Ok(());
        }
        if stop.load(Ordering::SeqCst) {
            bail!("stopped while waiting for the local {stage} stage");
        }
        if Instant::now() > deadline {
            bail!("the local {stage} stage did not connect to this bridge in time");
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}
