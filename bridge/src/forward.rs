//! The two forwarding directions of a bridge, each in its own thread with its own
//! iceoryx2 node: iceoryx2 -> Zenoh (wake on the listener, encode, put) and Zenoh ->
//! iceoryx2 (receive, check the version, decode, publish and notify). On the host, the
//! first stamps each input's departure and the second writes the bridge stamps into
//! the remote's answer ([`Stamps::bridge_out_ns`], [`Stamps::bridge_in_ns`]).

use crate::wire::{decode, encode};
use anyhow::{anyhow, Context, Result};
use asmc_cbf::msg::{now_ns, Nominal, Safe, Stamps, State};
use asmc_cbf::names::RunId;
use iceoryx2::node::Node;
use iceoryx2::prelude::ZeroCopySend;
use runtime::live::stage::for_each_message;
use runtime::live::STOP_POLL_NS;
use runtime::services::{self, Channel, Ipc};
use serde::de::DeserializeOwned;
use serde::Serialize;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;
use zenoh::handlers::FifoChannelHandler;
use zenoh::pubsub::{Publisher, Subscriber};
use zenoh::sample::Sample;
use zenoh::Wait;

/// A ring message that crosses the bridge.
pub trait Wire:
    Copy + std::fmt::Debug + ZeroCopySend + Serialize + DeserializeOwned + Send + 'static
{
    fn seq(&self) -> u64;
    /// The stamps the message carries forward (none for `State`).
    fn stamps_mut(&mut self) -> Option<&mut Stamps>;
}

impl Wire for State {
    fn seq(&self) -> u64 {
        self.seq
    }
    fn stamps_mut(&mut self) -> Option<&mut Stamps> {
        None
    }
}
impl Wire for Nominal {
    fn seq(&self) -> u64 {
        self.seq
    }
    fn stamps_mut(&mut self) -> Option<&mut Stamps> {
        Some(&mut self.stamps)
    }
}
impl Wire for Safe {
    fn seq(&self) -> u64 {
        self.seq
    }
    fn stamps_mut(&mut self) -> Option<&mut Stamps> {
        Some(&mut self.stamps)
    }
}

/// Opens one ring service (`services::state`, `services::nominal`, ...).
pub type Open<T> = fn(&Node<Ipc>, &RunId) -> Result<Channel<T>>;

/// When each recent input left the host (by `seq`), for the bridge stamps.
pub struct Departures(Mutex<[(u64, u64); 64]>);

impl Default for Departures {
    fn default() -> Self {
        Departures(Mutex::new([(0, 0); 64]))
    }
}

impl Departures {
    pub fn record(&self, seq: u64, t: u64) {
        if let Ok(mut d) = self.0.lock() {
            d[(seq % 64) as usize] = (seq, t);
        }
    }
    pub fn lookup(&self, seq: u64) -> Option<u64> {
        let d = self.0.lock().ok()?;
        let (s, t) = d[(seq % 64) as usize];
        (s == seq && t != 0).then_some(t)
    }
}

/// iceoryx2 -> Zenoh until `stop`.
pub fn iox_to_zenoh<T: Wire>(
    run: &RunId,
    node_name: &str,
    open: Open<T>,
    publisher: Publisher<'static>,
    departures: Option<Arc<Departures>>,
    stop: &AtomicBool,
) -> Result<()> {
    let node = services::node(run, node_name)?;
    let rx = open(&node, run)?.receiver()?;
    let mut n = 0u64;
    let r = for_each_message(&rx, stop, |m| {
        if n == 0 {
            eprintln!(
                "zenoh-bridge: first message out on {}",
                publisher.key_expr()
            );
        }
        n += 1;
        if let Some(d) = &departures {
            d.record(m.seq(), now_ns());
        }
        publisher
            .put(encode(m))
            .wait()
            .map_err(|e| anyhow!("zenoh put on {}: {e}", publisher.key_expr()))
    });
    eprintln!("zenoh-bridge: {n} messages out on {}", publisher.key_expr());
    r
}

/// Zenoh -> iceoryx2 until `stop`. A payload of another wire version or a malformed
/// one ends the bridge with the reason (a peer that speaks another format is not a
/// peer to drive a robot with).
pub fn zenoh_to_iox<T: Wire>(
    run: &RunId,
    node_name: &str,
    open: Open<T>,
    subscriber: Subscriber<FifoChannelHandler<Sample>>,
    departures: Option<Arc<Departures>>,
    stop: &AtomicBool,
) -> Result<()> {
    let node = services::node(run, node_name)?;
    let tx = open(&node, run)?.sender()?;
    let poll = Duration::from_nanos(STOP_POLL_NS);
    let mut n = 0u64;
    while !stop.load(Ordering::SeqCst) {
        let Some(sample) = subscriber
            .recv_timeout(poll)
            .map_err(|e| anyhow!("zenoh subscriber {}: {e}", subscriber.key_expr()))?
        else {
            continue;
        };
        if n == 0 {
            eprintln!(
                "zenoh-bridge: first message in on {}",
                subscriber.key_expr()
            );
        }
        n += 1;
        let bytes = sample.payload().to_bytes();
        let mut m: T =
            decode(&bytes).with_context(|| format!("a message on {}", subscriber.key_expr()))?;
        if let Some(d) = &departures {
            let out = d.lookup(m.seq()).unwrap_or(0);
            if let Some(s) = m.stamps_mut() {
                s.bridge_out_ns = out;
                s.bridge_in_ns = now_ns();
            }
        }
        tx.send(m)?;
    }
    eprintln!("zenoh-bridge: {n} messages in on {}", subscriber.key_expr());
    Ok(())
}
