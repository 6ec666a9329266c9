//! The messages of the live loop: `#[repr(C)]`, fixed-size, [`ZeroCopySend`] types that
//! iceoryx2 places in shared memory, one per hop of the ring (ARCHITECTURE, data flow):
//!
//! ```text
//! plant-proc --State--> controller-proc --Nominal--> cbf-proc --Safe--> plant-proc
//!                                                         plant-proc --Record--> supervisor
//! ```
//!
//! Every message carries `seq` (the tick `k` it belongs to) and `stamp_ns`, the
//! CLOCK_MONOTONIC time at which it was published ([`now_ns`]; the clock is
//! system-wide, so stamps from different processes compare directly). Each stage copies
//! the stamps of the messages it consumed into the one it publishes, so the plant, at
//! the end of the ring, knows every hop's latency and every stage's compute time.
//!
//! Units are in the field names (`_m`, `_rad`, `_mps`, `_radps`, `_ns`). Flags are `u8`
//! (0/1) and codes are `u8` enums with `from_u8` decoders, because `bool` and Rust enums
//! do not have a stable cross-process representation that a reader may trust.
//!
//! Everything the run log needs rides along (`Safe` carries the nominal command, the
//! adaptive gains, the barrier values and the filter's flags), so the plant can build a
//! complete [`crate::log::LogRow`] per period without a second channel.

use crate::config::MAX_OBSTACLES;
use crate::geometry::{Command, Pose};
use crate::log::{FilterPath, LogRow};
use crate::reference::RefSample;
use iceoryx2_bb_derive_macros::ZeroCopySend;
use iceoryx2_bb_elementary_traits::zero_copy_send::ZeroCopySend;
use serde::{Deserialize, Serialize};

/// CLOCK_MONOTONIC now, ns. System-wide: stamps of different processes compare.
pub fn now_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec; CLOCK_MONOTONIC always exists on Linux.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// The pose the plant measured at tick `seq`, published at the start of the period.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend, Serialize, Deserialize)]
#[repr(C)]
#[type_name("asmc_cbf::State")]
pub struct State {
    /// Tick k.
    pub seq: u64,
    /// Publish time, CLOCK_MONOTONIC ns.
    pub stamp_ns: u64,
    /// Simulated time of the tick, `k * dt`, s.
    pub t_s: f64,
    /// Measured pose (delayed, noisy when configured).
    pub x_m: f64,
    pub y_m: f64,
    pub theta_rad: f64,
    /// The command the plant applied over the previous period (tick k-1), saturated;
    /// 0 at tick 0. The controller compares it with its own nominal command of k-1 to
    /// tell whether the filter or the box overrode it (ASMC: freeze the adaptation).
    pub applied_v_mps: f64,
    pub applied_w_radps: f64,
}

impl State {
    pub fn pose(&self) -> Pose {
        Pose::new(self.x_m, self.y_m, self.theta_rad)
    }

    /// The command applied over the previous period.
    pub fn applied(&self) -> Command {
        Command::new(self.applied_v_mps, self.applied_w_radps)
    }
}

/// The reference sample the controller used (eq. 9), carried to the log.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend, Serialize, Deserialize)]
#[repr(C)]
pub struct RefWire {
    pub x_m: f64,
    pub y_m: f64,
    pub theta_rad: f64,
    pub v_mps: f64,
    pub w_radps: f64,
}

impl From<&RefSample> for RefWire {
    fn from(r: &RefSample) -> Self {
        Self {
            x_m: r.x_m,
            y_m: r.y_m,
            theta_rad: r.theta_rad,
            v_mps: r.v_mps,
            w_radps: r.w_radps,
        }
    }
}

/// Stamps gathered along the ring, CLOCK_MONOTONIC ns (0 = not reached).
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend, Serialize, Deserialize)]
#[repr(C)]
pub struct Stamps {
    /// Plant published `State`.
    pub state_pub_ns: u64,
    /// Controller took `State` from its queue.
    pub ctrl_recv_ns: u64,
    /// Controller published `Nominal`.
    pub ctrl_pub_ns: u64,
    /// Filter took `Nominal` from its queue.
    pub cbf_recv_ns: u64,
    /// Filter published `Safe`.
    pub cbf_pub_ns: u64,
    /// Controller step time (reference sample + control law), ns.
    pub ctrl_compute_ns: u64,
    /// Filter step time, ns.
    pub cbf_compute_ns: u64,
    /// Split runs only (0 otherwise): the host's Zenoh bridge sent this tick's input
    /// to the remote stage, and published the remote stage's answer into the host's
    /// iceoryx2. Both on the host's clock, so their difference is valid across hosts.
    pub bridge_out_ns: u64,
    pub bridge_in_ns: u64,
}

/// Serde for the `[f64; MAX_OBSTACLES]` arrays (serde derives arrays up to 32): a
/// sequence of exactly `MAX_OBSTACLES` numbers.
mod obstacle_array {
    use super::MAX_OBSTACLES;
    use serde::de::Error;
    use serde::{Deserialize, Deserializer, Serializer};

    pub fn serialize<S: Serializer>(a: &[f64; MAX_OBSTACLES], s: S) -> Result<S::Ok, S::Error> {
        s.collect_seq(a.iter())
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<[f64; MAX_OBSTACLES], D::Error> {
        let v = Vec::<f64>::deserialize(d)?;
        let n = v.len();
        v.try_into()
            .map_err(|_| D::Error::custom(format!("expected {MAX_OBSTACLES} numbers, got {n}")))
    }
}

/// The controller's nominal command for tick `seq`.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend, Serialize, Deserialize)]
#[repr(C)]
#[type_name("asmc_cbf::Nominal")]
pub struct Nominal {
    pub seq: u64,
    /// Publish time, CLOCK_MONOTONIC ns.
    pub stamp_ns: u64,
    pub stamps: Stamps,
    /// The measured pose the command was computed from (the filter needs it too).
    pub x_m: f64,
    pub y_m: f64,
    pub theta_rad: f64,
    pub reference: RefWire,
    /// Nominal command, not saturated (the filter enforces the box).
    pub v_mps: f64,
    pub w_radps: f64,
    /// Adaptive gains `rho1_hat, rho2_hat` used for this command (eq. 40-41).
    pub rho: [f64; 2],
    /// Sliding variables `s1, s2` (eq. 28).
    pub s: [f64; 2],
    /// The command the plant applied over the period before (from [`State`]): the
    /// filter's pose observer predicts with it.
    pub applied_v_mps: f64,
    pub applied_w_radps: f64,
}

impl Nominal {
    /// The controller's answer to `state`: its command `u`, gains `rho` and sliding
    /// variables `s`, computed from the reference sample `r`. The measured pose is
    /// carried forward for the filter; the stamps are the stage loop's to fill.
    pub fn reply(state: &State, r: &RefSample, u: Command, rho: [f64; 2], s: [f64; 2]) -> Self {
        Self {
            seq: state.seq,
            x_m: state.x_m,
            y_m: state.y_m,
            theta_rad: state.theta_rad,
            reference: RefWire::from(r),
            v_mps: u.v_mps,
            w_radps: u.w_radps,
            rho,
            s,
            applied_v_mps: state.applied_v_mps,
            applied_w_radps: state.applied_w_radps,
            ..Self::default()
        }
    }

    pub fn pose(&self) -> Pose {
        Pose::new(self.x_m, self.y_m, self.theta_rad)
    }
    pub fn command(&self) -> Command {
        Command::new(self.v_mps, self.w_radps)
    }
    /// The command the plant applied over the period before this tick.
    pub fn applied(&self) -> Command {
        Command::new(self.applied_v_mps, self.applied_w_radps)
    }
}

/// Why the filter stage published what it published.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum SafeStatus {
    /// The filter ran on a finite nominal command.
    Ok = 0,
    /// The nominal command was not finite: the filter refused it and the command
    /// fields are 0; the plant treats the message as a fault.
    NominalRejected = 1,
}

impl SafeStatus {
    pub fn from_u8(v: u8) -> Option<Self> {
        match v {
            0 => Some(Self::Ok),
            1 => Some(Self::NominalRejected),
            _ => None,
        }
    }
}

/// Encode a [`FilterPath`] for the wire.
pub fn path_to_u8(p: FilterPath) -> u8 {
    FilterPath::ALL.iter().position(|q| *q == p).unwrap_or(0) as u8
}

/// Decode a [`FilterPath`]; unknown codes read as `Fallback` (the conservative one).
pub fn path_from_u8(v: u8) -> FilterPath {
    FilterPath::ALL
        .get(v as usize)
        .copied()
        .unwrap_or(FilterPath::Fallback)
}

/// The filter's safe command for tick `seq`, with everything the log needs.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[repr(C)]
#[type_name("asmc_cbf::Safe")]
pub struct Safe {
    pub seq: u64,
    /// Publish time, CLOCK_MONOTONIC ns.
    pub stamp_ns: u64,
    pub stamps: Stamps,
    /// Safe command: finite and within the input limits when `status` is `Ok`.
    pub v_mps: f64,
    pub w_radps: f64,
    /// Copied from `Nominal`, for the log.
    pub nominal_v_mps: f64,
    pub nominal_w_radps: f64,
    pub rho: [f64; 2],
    pub s: [f64; 2],
    pub reference: RefWire,
    /// Measured pose the commands were computed from.
    pub x_m: f64,
    pub y_m: f64,
    pub theta_rad: f64,
    /// Barrier value per obstacle, m^2; 0 beyond `n_obstacles`.
    #[serde(with = "obstacle_array")]
    pub h: [f64; MAX_OBSTACLES],
    pub n_obstacles: u32,
    /// [`SafeStatus`] code.
    pub status: u8,
    /// [`FilterPath`] code ([`path_to_u8`]).
    pub path: u8,
    /// 1 when the filter changed the command.
    pub active: u8,
    /// 1 when the barrier could not be met within the box.
    pub infeasible: u8,
    /// The pose the filter's rows were built at (its pose observer's estimate under
    /// sensor noise, else the measured pose).
    pub filter_pose: [f64; 3],
    /// The sensor margin the rows added to every radius, m.
    pub sensor_margin_m: f64,
}

impl Default for Safe {
    fn default() -> Self {
        Self {
            seq: 0,
            stamp_ns: 0,
            stamps: Stamps::default(),
            v_mps: 0.0,
            w_radps: 0.0,
            nominal_v_mps: 0.0,
            nominal_w_radps: 0.0,
            rho: [0.0; 2],
            s: [0.0; 2],
            reference: RefWire::default(),
            x_m: 0.0,
            y_m: 0.0,
            theta_rad: 0.0,
            h: [0.0; MAX_OBSTACLES],
            n_obstacles: 0,
            status: SafeStatus::Ok as u8,
            path: 0,
            active: 0,
            infeasible: 0,
            filter_pose: [0.0; 3],
            sensor_margin_m: 0.0,
        }
    }
}

impl Safe {
    /// The filter's answer to `n` before the filter has run: everything the log needs
    /// carried forward from the nominal message, and the nominal command as the safe
    /// one. The filter stage then sets the command and the barrier fields.
    pub fn reply(n: &Nominal) -> Self {
        Self {
            seq: n.seq,
            stamps: n.stamps,
            v_mps: n.v_mps,
            w_radps: n.w_radps,
            nominal_v_mps: n.v_mps,
            nominal_w_radps: n.w_radps,
            rho: n.rho,
            s: n.s,
            reference: n.reference,
            x_m: n.x_m,
            y_m: n.y_m,
            theta_rad: n.theta_rad,
            filter_pose: [n.x_m, n.y_m, n.theta_rad],
            ..Self::default()
        }
    }

    /// The answer to a nominal command (or pose) that is not finite: the filter did not
    /// run, the status says so, and the plant applies its failsafe.
    pub fn rejected(n: &Nominal) -> Self {
        Self {
            v_mps: 0.0,
            w_radps: 0.0,
            status: SafeStatus::NominalRejected as u8,
            path: path_to_u8(FilterPath::Fallback),
            ..Self::reply(n)
        }
    }

    pub fn command(&self) -> Command {
        Command::new(self.v_mps, self.w_radps)
    }
}

/// What the plant found when it looked for command k at tick k+1.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[repr(u8)]
pub enum Fault {
    #[default]
    None = 0,
    /// No command k arrived.
    Missing = 1,
    /// Command k was published after the deadline (tick k+1).
    Late = 2,
    /// Only commands of other ticks arrived.
    Stale = 3,
    /// The command was NaN/infinite or the filter rejected a non-finite nominal.
    NonFinite = 4,
    /// The command exceeds the input limits.
    OutOfLimits = 5,
}

impl Fault {
    pub const ALL: [Fault; 6] = [
        Fault::None,
        Fault::Missing,
        Fault::Late,
        Fault::Stale,
        Fault::NonFinite,
        Fault::OutOfLimits,
    ];
    pub fn from_u8(v: u8) -> Fault {
        Self::ALL.get(v as usize).copied().unwrap_or(Fault::Missing)
    }
    pub fn as_str(self) -> &'static str {
        match self {
            Fault::None => "none",
            Fault::Missing => "missing",
            Fault::Late => "late",
            Fault::Stale => "stale",
            Fault::NonFinite => "non_finite",
            Fault::OutOfLimits => "out_of_limits",
        }
    }
    /// The fault named `s` (as [`Fault::as_str`] writes it).
    pub fn parse(s: &str) -> Option<Fault> {
        Self::ALL.into_iter().find(|f| f.as_str() == s)
    }
    /// A deadline miss: no usable command k by tick k+1 because of timing.
    pub fn is_deadline_miss(self) -> bool {
        matches!(self, Fault::Missing | Fault::Late | Fault::Stale)
    }
}

/// Which command the plant applied over a period.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[repr(u8)]
pub enum CommandSource {
    /// Command k from the filter.
    #[default]
    Fresh = 0,
    /// Failsafe: the last good command, held.
    Hold = 1,
    /// Failsafe: zero (the hold ran out).
    Brake = 2,
    /// The stop every way out of a started run ends with: the plant commands zero for
    /// one last logged period (end, interrupt, stage failure, hang, error, supervisor
    /// gone). Not a failsafe period.
    Stop = 3,
}

impl CommandSource {
    pub fn from_u8(v: u8) -> CommandSource {
        match v {
            0 => Self::Fresh,
            1 => Self::Hold,
            3 => Self::Stop,
            _ => Self::Brake,
        }
    }
    /// The source named `s` (as [`CommandSource::as_str`] writes it).
    pub fn parse(s: &str) -> Option<CommandSource> {
        [Self::Fresh, Self::Hold, Self::Brake, Self::Stop]
            .into_iter()
            .find(|c| c.as_str() == s)
    }
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Fresh => "fresh",
            Self::Hold => "hold",
            Self::Brake => "brake",
            Self::Stop => "stop",
        }
    }
}

/// Kind of a [`Record`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum RecordKind {
    /// Every port is connected; tick 0 follows.
    Started = 0,
    /// One control period (a log row).
    Period = 1,
    /// The plant finished (`seq` = number of periods run) and is about to exit.
    Finished = 2,
    /// Lockstep: no command came within `live.lockstep_timeout_s`; `seq` is the
    /// [`HungStage`] code of the stage that did not answer.
    Hung = 3,
}

/// Which stage of the ring did not answer (the plant sees whether `Nominal k` was
/// published: if so the filter hung, else the controller).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u64)]
pub enum HungStage {
    Controller = 1,
    Filter = 2,
}

impl HungStage {
    pub fn from_u64(v: u64) -> Option<Self> {
        match v {
            1 => Some(Self::Controller),
            2 => Some(Self::Filter),
            _ => None,
        }
    }
}

impl RecordKind {
    pub fn from_u8(v: u8) -> Option<Self> {
        match v {
            0 => Some(Self::Started),
            1 => Some(Self::Period),
            2 => Some(Self::Finished),
            3 => Some(Self::Hung),
            _ => None,
        }
    }
}

/// Plant -> supervisor: one per control period (plus start and finish markers). The
/// supervisor turns them into the run log and the latency histograms.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("asmc_cbf::Record")]
pub struct Record {
    pub seq: u64,
    /// Publish time, CLOCK_MONOTONIC ns.
    pub stamp_ns: u64,
    /// [`RecordKind`] code.
    pub kind: u8,
    /// [`Fault`] code of this period.
    pub fault: u8,
    /// [`CommandSource`] code of this period.
    pub source: u8,
    /// [`FilterPath`] code.
    pub path: u8,
    pub active: u8,
    pub infeasible: u8,
    pub _pad: [u8; 2],
    pub n_obstacles: u32,
    pub t_s: f64,
    /// True pose at the tick.
    pub pose: [f64; 3],
    /// Measured pose at the tick.
    pub measured: [f64; 3],
    pub reference: RefWire,
    pub u_nom: [f64; 2],
    pub u_safe: [f64; 2],
    pub u_applied: [f64; 2],
    pub rho: [f64; 2],
    pub s: [f64; 2],
    pub h: [f64; MAX_OBSTACLES],
    pub clearance_m: [f64; MAX_OBSTACLES],
    /// Stamps of command k (zeros when it never arrived).
    pub stamps: Stamps,
    /// Plant took `Safe` k from its queue, ns (0 = never).
    pub plant_recv_ns: u64,
    /// Plant work of the tick (advance + measure + publish), ns.
    pub plant_compute_ns: u64,
    /// Realtime clock: how late the plant woke for this tick's deadline, ns.
    pub tick_overshoot_ns: u64,
    /// Faults counted so far (all kinds).
    pub faults_total: u64,
    /// Commands of earlier ticks that reached the plant while it waited for this
    /// period's: bit `i` set means `Safe` of tick `seq - 1 - i` arrived (the
    /// controller computed it after its deadline, e.g. after a stall). `lab replay`
    /// steps its controller on exactly these ticks, as the live one did.
    pub stale_mask: u64,
    /// The pose the filter's rows were built at (`Safe::filter_pose`).
    pub filter_pose: [f64; 3],
    /// The sensor margin of the filter's rows, m (`Safe::sensor_margin_m`).
    pub sensor_margin_m: f64,
}

impl Default for Record {
    fn default() -> Self {
        Self {
            seq: 0,
            stamp_ns: 0,
            kind: RecordKind::Period as u8,
            fault: 0,
            source: 0,
            path: 0,
            active: 0,
            infeasible: 0,
            _pad: [0; 2],
            n_obstacles: 0,
            t_s: 0.0,
            pose: [0.0; 3],
            measured: [0.0; 3],
            reference: RefWire::default(),
            u_nom: [0.0; 2],
            u_safe: [0.0; 2],
            u_applied: [0.0; 2],
            rho: [0.0; 2],
            s: [0.0; 2],
            h: [0.0; MAX_OBSTACLES],
            clearance_m: [0.0; MAX_OBSTACLES],
            stamps: Stamps::default(),
            plant_recv_ns: 0,
            plant_compute_ns: 0,
            tick_overshoot_ns: 0,
            faults_total: 0,
            stale_mask: 0,
            filter_pose: [0.0; 3],
            sensor_margin_m: 0.0,
        }
    }
}

/// The ticks of `stale_mask` for the period of tick `seq`, oldest first.
pub fn stale_seqs(seq: u64, stale_mask: u64) -> impl Iterator<Item = u64> {
    (0..64u64)
        .rev()
        .filter(move |i| stale_mask & (1 << i) != 0 && *i < seq)
        .map(move |i| seq - 1 - i)
}

/// The `stale_mask` bit of a command of tick `got` seen in the period of tick `seq`
/// (0 for the period's own tick, a later one, or one more than 64 ticks old).
pub fn stale_bit(seq: u64, got: u64) -> u64 {
    match seq.checked_sub(got + 1) {
        Some(i) if i < 64 => 1 << i,
        _ => 0,
    }
}

fn pose3(p: &[f64; 3]) -> Pose {
    Pose::new(p[0], p[1], p[2])
}

impl Record {
    /// The log row of this period, exactly as the lab executor would write it.
    pub fn to_log_row(&self) -> LogRow {
        let r = RefSample {
            t_s: self.t_s,
            x_m: self.reference.x_m,
            y_m: self.reference.y_m,
            theta_rad: self.reference.theta_rad,
            v_mps: self.reference.v_mps,
            w_radps: self.reference.w_radps,
            ..RefSample::default()
        };
        let mut row = LogRow::new(
            self.seq,
            self.t_s,
            pose3(&self.pose),
            pose3(&self.measured),
            &r,
        );
        row.u_nom = Command::new(self.u_nom[0], self.u_nom[1]);
        row.u_safe = Command::new(self.u_safe[0], self.u_safe[1]);
        row.u_applied = Command::new(self.u_applied[0], self.u_applied[1]);
        row.rho = self.rho;
        row.s = self.s;
        row.n_obstacles = (self.n_obstacles as usize).min(MAX_OBSTACLES);
        row.h = self.h;
        row.clearance_m = self.clearance_m;
        row.filter_path = path_from_u8(self.path);
        row.filter_active = self.active != 0;
        row.filter_infeasible = self.infeasible != 0;
        row.filter_pose = pose3(&self.filter_pose);
        row.sensor_margin_m = self.sensor_margin_m;
        row
    }

    pub fn kind(&self) -> Option<RecordKind> {
        RecordKind::from_u8(self.kind)
    }
    pub fn fault(&self) -> Fault {
        Fault::from_u8(self.fault)
    }
    pub fn source(&self) -> CommandSource {
        CommandSource::from_u8(self.source)
    }
}

/// Bare-ring benchmark message (`runtime bench`, part b): only stamps.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("asmc_cbf::Ping")]
pub struct Ping {
    pub seq: u64,
    pub stamp_ns: u64,
    /// Same size class as the live messages would not change much; keep it small.
    pub hops: u32,
    pub _pad: u32,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn messages_are_fixed_size_and_plain() {
        // Sizes are part of the wire contract between processes built together.
        // State: seq, stamp, t, pose (3), the applied command (2): 8 x 8 bytes.
        assert_eq!(std::mem::size_of::<State>(), 64);
        assert!(std::mem::size_of::<Safe>() < 1024); // 720 with MAX_OBSTACLES = 64
                                                     // 1320 bytes with MAX_OBSTACLES = 64 (two arrays of 64 f64: h, clearance).
        assert!(std::mem::size_of::<Record>() < 2048);
        assert_eq!(std::mem::align_of::<Record>(), 8);
    }

    #[test]
    fn now_ns_is_monotonic() {
        let a = now_ns();
        let b = now_ns();
        assert!(b >= a && a > 0);
    }

    #[test]
    fn codes_round_trip() {
        for p in FilterPath::ALL {
            assert_eq!(path_from_u8(path_to_u8(p)), p);
        }
        for f in Fault::ALL {
            assert_eq!(Fault::from_u8(f as u8), f);
        }
        for c in [
            CommandSource::Fresh,
            CommandSource::Hold,
            CommandSource::Brake,
            CommandSource::Stop,
        ] {
            assert_eq!(CommandSource::parse(c.as_str()), Some(c));
        }
        assert_eq!(Fault::parse("late"), Some(Fault::Late));
        assert_eq!(Fault::parse("bogus"), None);
        let seqs: Vec<u64> = stale_seqs(10, stale_bit(10, 7) | stale_bit(10, 9)).collect();
        assert_eq!(seqs, [7, 9]);
        assert_eq!(stale_bit(10, 10), 0);
        assert_eq!(stale_bit(100, 20), 0, "more than 64 ticks old");
        assert_eq!(stale_seqs(0, u64::MAX).count(), 0);
        assert_eq!(path_from_u8(200), FilterPath::Fallback);
        assert_eq!(CommandSource::from_u8(2), CommandSource::Brake);
    }

    #[test]
    fn record_rebuilds_the_log_row_bit_for_bit() {
        let r = RefSample {
            t_s: 0.1,
            x_m: 1.0,
            y_m: 2.0,
            theta_rad: 0.3,
            v_mps: 1.5,
            w_radps: -0.2,
            ..RefSample::default()
        };
        let mut want = LogRow::new(
            5,
            0.1,
            Pose::new(0.9, 2.1, 0.25),
            Pose::new(0.91, 2.0, 0.2),
            &r,
        );
        want.u_nom = Command::new(1.0, 0.5);
        want.u_safe = Command::new(0.9, 0.4);
        want.u_applied = Command::new(0.9, 0.4);
        want.rho = [0.1, 0.2];
        want.s = [0.01, -0.02];
        want.n_obstacles = 1;
        want.h[0] = 3.0;
        want.clearance_m[0] = 1.2;
        want.filter_path = FilterPath::ClosedForm;
        want.filter_active = true;
        let rec = Record {
            seq: 5,
            t_s: 0.1,
            pose: [0.9, 2.1, 0.25],
            measured: [0.91, 2.0, 0.2],
            reference: RefWire::from(&r),
            u_nom: [1.0, 0.5],
            u_safe: [0.9, 0.4],
            u_applied: [0.9, 0.4],
            rho: [0.1, 0.2],
            s: [0.01, -0.02],
            n_obstacles: 1,
            h: want.h,
            clearance_m: want.clearance_m,
            path: path_to_u8(FilterPath::ClosedForm),
            active: 1,
            ..Record::default()
        };
        assert_eq!(rec.to_log_row(), want);
    }
}
