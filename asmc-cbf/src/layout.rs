//! The byte layout of the live ring's messages, for clients in other languages
//! (`examples/python/watch.py`): per message its service, its iceoryx2 `type_name`,
//! its size and alignment, and each field's offset, type and unit, computed with
//! `core::mem::offset_of!` from the `#[repr(C)]` types themselves. [`table`] renders it
//! as the README's Markdown table, and a test compares the two, so the documented
//! layout cannot drift from the code.

use crate::config::MAX_OBSTACLES;
use crate::msg::{Nominal, Record, Safe, State};
use crate::names::suffix;
use core::mem::{align_of, offset_of, size_of};

/// One field: byte offset, name (nested fields dotted), type, unit or meaning.
pub type Field = (usize, String, String, &'static str);

/// One message of the ring.
pub struct Message {
    /// Service suffix: the service is `<run id>/<suffix>`.
    pub service: &'static str,
    pub type_name: &'static str,
    pub size: usize,
    pub align: usize,
    pub fields: Vec<Field>,
}

macro_rules! f {
    ($t:ty, $($f:ident).+, $ty:expr, $unit:expr) => {
        (
            offset_of!($t, $($f).+),
            String::from(stringify!($($f).+)),
            String::from($ty),
            $unit,
        )
    };
}

fn stamps(base: usize) -> Vec<Field> {
    use crate::msg::Stamps;
    [
        f!(
            Stamps,
            state_pub_ns,
            "u64",
            "plant published State, CLOCK_MONOTONIC ns"
        ),
        f!(Stamps, ctrl_recv_ns, "u64", "controller took State, ns"),
        f!(
            Stamps,
            ctrl_pub_ns,
            "u64",
            "controller published Nominal, ns"
        ),
        f!(Stamps, cbf_recv_ns, "u64", "filter took Nominal, ns"),
        f!(Stamps, cbf_pub_ns, "u64", "filter published Safe, ns"),
        f!(Stamps, ctrl_compute_ns, "u64", "controller step time, ns"),
        f!(Stamps, cbf_compute_ns, "u64", "filter step time, ns"),
        f!(
            Stamps,
            bridge_out_ns,
            "u64",
            "split runs: host bridge sent the input to the remote stage, ns (else 0)"
        ),
        f!(
            Stamps,
            bridge_in_ns,
            "u64",
            "split runs: host bridge published the remote answer, ns (else 0)"
        ),
    ]
    .into_iter()
    .map(|(o, n, t, u)| (base + o, n, t, u))
    .collect()
}

fn nested(prefix: &'static str, mut v: Vec<Field>) -> Vec<Field> {
    for f in &mut v {
        f.1 = format!("{prefix}.{}", f.1);
    }
    v
}

fn reference(base: usize) -> Vec<Field> {
    use crate::msg::RefWire;
    [
        f!(RefWire, x_m, "f64", "reference X, m"),
        f!(RefWire, y_m, "f64", "reference Y, m"),
        f!(RefWire, theta_rad, "f64", "reference heading, rad"),
        f!(RefWire, v_mps, "f64", "reference forward speed, m/s"),
        f!(RefWire, w_radps, "f64", "reference yaw rate, rad/s"),
    ]
    .into_iter()
    .map(|(o, n, t, u)| (base + o, n, t, u))
    .collect()
}

fn arr(n: usize) -> String {
    format!("f64[{n}]")
}

fn state_fields() -> Vec<Field> {
    let mut state = vec![
        f!(State, seq, "u64", "tick k"),
        f!(State, stamp_ns, "u64", "publish time, CLOCK_MONOTONIC ns"),
        f!(State, t_s, "f64", "simulated time k dt, s"),
        f!(State, x_m, "f64", "measured X, m"),
        f!(State, y_m, "f64", "measured Y, m"),
        f!(State, theta_rad, "f64", "measured heading, rad"),
        f!(
            State,
            applied_v_mps,
            "f64",
            "v applied over period k-1, m/s"
        ),
        f!(
            State,
            applied_w_radps,
            "f64",
            "w applied over period k-1, rad/s"
        ),
    ];
    state.sort_by_key(|f| f.0);
    state
}

fn nominal_fields() -> Vec<Field> {
    let mut nominal = vec![
        f!(Nominal, seq, "u64", "tick k"),
        f!(Nominal, stamp_ns, "u64", "publish time, ns"),
        f!(Nominal, x_m, "f64", "measured X the command is for, m"),
        f!(Nominal, y_m, "f64", "measured Y, m"),
        f!(Nominal, theta_rad, "f64", "measured heading, rad"),
        f!(Nominal, v_mps, "f64", "nominal v (not saturated), m/s"),
        f!(Nominal, w_radps, "f64", "nominal w, rad/s"),
        f!(Nominal, rho, "f64[2]", "adaptive gains rho1_hat, rho2_hat"),
        f!(Nominal, s, "f64[2]", "sliding variables s1, s2"),
        f!(
            Nominal,
            applied_v_mps,
            "f64",
            "v applied over period k-1 (from State), m/s"
        ),
        f!(
            Nominal,
            applied_w_radps,
            "f64",
            "w applied over period k-1, rad/s"
        ),
    ];
    nominal.extend(nested("stamps", stamps(offset_of!(Nominal, stamps))));
    nominal.extend(nested(
        "reference",
        reference(offset_of!(Nominal, reference)),
    ));
    nominal.sort_by_key(|f| f.0);
    nominal
}

fn safe_fields() -> Vec<Field> {
    let mut safe = vec![
        f!(Safe, seq, "u64", "tick k"),
        f!(Safe, stamp_ns, "u64", "publish time, ns"),
        f!(Safe, v_mps, "f64", "safe v, m/s"),
        f!(Safe, w_radps, "f64", "safe w, rad/s"),
        f!(Safe, nominal_v_mps, "f64", "nominal v, m/s"),
        f!(Safe, nominal_w_radps, "f64", "nominal w, rad/s"),
        f!(Safe, rho, "f64[2]", "adaptive gains"),
        f!(Safe, s, "f64[2]", "sliding variables"),
        f!(Safe, x_m, "f64", "measured X, m"),
        f!(Safe, y_m, "f64", "measured Y, m"),
        f!(Safe, theta_rad, "f64", "measured heading, rad"),
        f!(
            Safe,
            h,
            arr(MAX_OBSTACLES),
            "barrier value per obstacle, m^2 (0 beyond n_obstacles)"
        ),
        f!(Safe, n_obstacles, "u32", "obstacles in use"),
        f!(Safe, status, "u8", "0 ok, 1 nominal rejected (non-finite)"),
        f!(
            Safe,
            path,
            "u8",
            "filter path code (log.rs FilterPath::ALL order)"
        ),
        f!(Safe, active, "u8", "1: the filter changed the command"),
        f!(Safe, infeasible, "u8", "1: barrier not met within the box"),
        f!(
            Safe,
            filter_pose,
            "f64[3]",
            "pose the rows were built at (observer's estimate under noise), X m, Y m, rad"
        ),
        f!(
            Safe,
            sensor_margin_m,
            "f64",
            "sensor margin the rows added, m"
        ),
    ];
    safe.extend(nested("stamps", stamps(offset_of!(Safe, stamps))));
    safe.extend(nested("reference", reference(offset_of!(Safe, reference))));
    safe.sort_by_key(|f| f.0);
    safe
}

fn record_fields() -> Vec<Field> {
    let mut record = vec![
        f!(Record, seq, "u64", "tick k (Finished: periods run)"),
        f!(Record, stamp_ns, "u64", "publish time, ns"),
        f!(
            Record,
            kind,
            "u8",
            "0 started, 1 period, 2 finished, 3 hung"
        ),
        f!(
            Record,
            fault,
            "u8",
            "0 none, 1 missing, 2 late, 3 stale, 4 non_finite, 5 out_of_limits"
        ),
        f!(Record, source, "u8", "0 fresh, 1 hold, 2 brake, 3 stop"),
        f!(Record, path, "u8", "filter path code"),
        f!(Record, active, "u8", "1: the filter changed the command"),
        f!(
            Record,
            infeasible,
            "u8",
            "1: barrier not met within the box"
        ),
        f!(Record, _pad, "u8[2]", "padding"),
        f!(Record, n_obstacles, "u32", "obstacles in use"),
        f!(Record, t_s, "f64", "simulated time, s"),
        f!(Record, pose, "f64[3]", "true pose X m, Y m, heading rad"),
        f!(
            Record,
            measured,
            "f64[3]",
            "measured pose X m, Y m, heading rad"
        ),
        f!(Record, u_nom, "f64[2]", "nominal v m/s, w rad/s"),
        f!(Record, u_safe, "f64[2]", "safe v m/s, w rad/s"),
        f!(
            Record,
            u_applied,
            "f64[2]",
            "applied (saturated) v m/s, w rad/s"
        ),
        f!(Record, rho, "f64[2]", "adaptive gains"),
        f!(Record, s, "f64[2]", "sliding variables"),
        f!(
            Record,
            h,
            arr(MAX_OBSTACLES),
            "barrier value per obstacle, m^2"
        ),
        f!(
            Record,
            clearance_m,
            arr(MAX_OBSTACLES),
            "min clearance per obstacle over the period, m"
        ),
        f!(
            Record,
            plant_recv_ns,
            "u64",
            "plant took Safe k, ns (0: never)"
        ),
        f!(
            Record,
            plant_compute_ns,
            "u64",
            "plant work of the tick, ns"
        ),
        f!(
            Record,
            tick_overshoot_ns,
            "u64",
            "how late the plant woke, ns"
        ),
        f!(Record, faults_total, "u64", "faults so far"),
        f!(
            Record,
            stale_mask,
            "u64",
            "bit i: Safe of tick seq-1-i arrived late this period"
        ),
        f!(
            Record,
            filter_pose,
            "f64[3]",
            "pose the filter's rows were built at, X m, Y m, rad"
        ),
        f!(
            Record,
            sensor_margin_m,
            "f64",
            "sensor margin of the filter's rows, m"
        ),
    ];
    record.extend(nested("stamps", stamps(offset_of!(Record, stamps))));
    record.extend(nested(
        "reference",
        reference(offset_of!(Record, reference)),
    ));
    record.sort_by_key(|f| f.0);
    record
}

/// Every message of the ring, in ring order.
pub fn messages() -> Vec<Message> {
    vec![
        Message {
            service: suffix::STATE,
            type_name: "asmc_cbf::State",
            size: size_of::<State>(),
            align: align_of::<State>(),
            fields: state_fields(),
        },
        Message {
            service: suffix::NOMINAL,
            type_name: "asmc_cbf::Nominal",
            size: size_of::<Nominal>(),
            align: align_of::<Nominal>(),
            fields: nominal_fields(),
        },
        Message {
            service: suffix::SAFE,
            type_name: "asmc_cbf::Safe",
            size: size_of::<Safe>(),
            align: align_of::<Safe>(),
            fields: safe_fields(),
        },
        Message {
            service: suffix::RECORD,
            type_name: "asmc_cbf::Record",
            size: size_of::<Record>(),
            align: align_of::<Record>(),
            fields: record_fields(),
        },
    ]
}

/// The README's table: one row per field, the service and type name on each message's
/// first row.
pub fn table() -> String {
    let mut s = String::from(
        "| service | type_name, size / align | offset | field | type | unit, meaning |\n\
         |---|---|---|---|---|---|\n",
    );
    for m in messages() {
        for (i, (off, name, ty, unit)) in m.fields.iter().enumerate() {
            let (svc, tn) = if i == 0 {
                (
                    format!("`<id>/{}`", m.service),
                    format!("`{}`, {} / {} B", m.type_name, m.size, m.align),
                )
            } else {
                (String::new(), String::new())
            };
            s.push_str(&format!(
                "| {svc} | {tn} | {off} | `{name}` | {ty} | {unit} |\n"
            ));
        }
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The fields of each message cover it without overlap or gap (but the padding
    /// at the end that alignment adds), so no field is missing from the table.
    #[test]
    fn the_fields_tile_each_message() {
        // (element size = alignment, count)
        let shape = |ty: &str| -> (usize, usize) {
            let (base, n) = match ty.split_once('[') {
                Some((b, n)) => (b, n.trim_end_matches(']').parse::<usize>().unwrap()),
                None => (ty, 1),
            };
            let size = match base {
                "u64" | "f64" => 8,
                "u32" => 4,
                "u8" => 1,
                other => panic!("type {other}"),
            };
            (size, n)
        };
        for m in messages() {
            let mut at: usize = 0;
            for (off, name, ty, _) in &m.fields {
                let (size, n) = shape(ty);
                // The only gap allowed is `repr(C)` padding up to the field's alignment.
                let aligned = at.div_ceil(size) * size;
                assert_eq!(
                    *off, aligned,
                    "{}: field {name} at {off}, expected {aligned}",
                    m.type_name
                );
                at = off + size * n;
            }
            assert!(
                m.size >= at && m.size - at < m.align,
                "{}: fields end at {at}, size {}",
                m.type_name,
                m.size
            );
        }
    }

    #[test]
    fn the_readme_documents_this_layout() {
        let readme = include_str!("../../README.md");
        let table = table();
        assert!(
            readme.contains(&table),
            "README.md's message table differs from the code; paste this in its place:\n{table}"
        );
    }
}
