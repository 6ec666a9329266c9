//! `hil-gateway`: stands in for `controller-proc` in the live loop (same arguments,
//! same iceoryx2 node and services): each `State` goes to the board over serial, the
//! board's reply is published as `Nominal` with the state's seq and stamps.
//!
//! - `hil-gateway --config RUN/config.toml --run-id ID` (started by the supervisor for a
//!   scenario with a `[hil]` section); writes the `hil.*` counters and the serial
//!   round-trip percentiles to `RUN/hil.json` (every 50 periods and at exit).
//! - `hil-gateway bench [--duration S] [--baud B] [--rate-hz R] [--out FILE]`: serial
//!   round trip and the board's step time on the emulated board.
//! - `hil-gateway probe [--port P] [--baud B] [--config FILE] [--periods N] [--emulator]`:
//!   the check to run first with a real board (baud, port, firmware, parameters, round
//!   trip; see [`hil_gateway::probe`]).
//!
//! A lost reply publishes a NaN command (the filter rejects it, the plant counts the
//! fault and holds its last good command). A lost link with `on_link_loss = "stop"`
//! exits with status 3 after writing the report; the supervisor ends the run.

use anyhow::Context;
use asmc_cbf::msg::Nominal;
use asmc_cbf::Command;
use controller_proc::asmc::overridden;
use hil_gateway::gateway::{Gateway, Step};
use hil_gateway::wire::state_flags;
use runtime::live::stage::run_controller;
use runtime::live::StageExit;
use std::path::Path;

fn write_report(path: Option<&Path>, g: &Gateway) {
    let Some(path) = path else { return };
    let text =
        serde_json::to_string_pretty(&serde_json::Value::Object(g.report())).unwrap_or_default();
    let tmp = path.with_extension("json.tmp");
    // The report is for the run folder; failing to write it does not touch the loop.
    let written = std::fs::write(&tmp, text)
        .map_err(|e| format!("writing {}: {e}", tmp.display()))
        .and_then(|()| {
            std::fs::rename(&tmp, path)
                .map_err(|e| format!("renaming {} to {}: {e}", tmp.display(), path.display()))
        });
    // Written every 50 periods: say it once.
    static WARNED: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);
    if let Err(e) = written {
        if !WARNED.swap(true, std::sync::atomic::Ordering::Relaxed) {
            eprintln!("hil-gateway: the HIL report (hil.json): {e}");
        }
    }
}

fn main() -> std::process::ExitCode {
    let argv: Vec<String> = std::env::args().collect();
    if argv.get(1).map(String::as_str) == Some("bench") {
        return hil_gateway::bench::main(&argv[2..]);
    }
    if argv.get(1).map(String::as_str) == Some("probe") {
        return hil_gateway::probe::main(&argv[2..]);
    }
    runtime::live::stage_main("hil-gateway", |args: runtime::live::StageArgs| {
        let (s, run) = args.load()?;
        let report = args.config.parent().map(|d| d.join("hil.json"));
        let mut g = Gateway::connect(&s).context("connecting to the board")?;
        eprintln!(
            "hil-gateway: board on {} acknowledged the parameters ({} baud)",
            g.port(),
            s.hil().map_or(0, |h| h.baud)
        );
        let mut periods = 0u64;
        let freeze = s.controllers().asmc.freeze_when_overridden;
        let mut last_u: Option<Command> = None;
        let mut governor = s.governor();
        let r = run_controller(&run, |state| {
            let r = s.reference().sample(state.t_s);
            // The board tracks the shaped reference (the safety layer's preview), its
            // clock governed on the host side as controller-proc's is, and
            // skips its adaptation update when its last command was overridden (the
            // filter bound or the box clipped), as controller-proc's ASMC does.
            let tracked = governor.tracked(&s, state.t_s, &state.pose());
            if state.seq > 0 {
                g.observe_applied(state.applied());
            }
            let overridden =
                state.seq > 0 && last_u.is_some_and(|u| overridden(u, state.applied()));
            g.set_state_flags(if freeze && overridden {
                state_flags::FREEZE_ADAPTATION
            } else {
                0
            });
            let step = g.step(state.seq, &tracked, &state.pose(), s.dt_s());
            last_u = match &step {
                Step::Publish(o) => Some(o.u),
                _ => None,
            };
            let out = match step {
                Step::Publish(o) => Nominal::reply(state, &r, o.u, o.rho, o.s),
                Step::Lost => Nominal::reply(
                    state,
                    &r,
                    Command::new(f64::NAN, f64::NAN),
                    g.gains(),
                    [0.0; 2],
                ),
                Step::LinkLost => {
                    return Err(StageExit {
                        code: 3,
                        message: format!(
                            "link to the board on {} lost ({} consecutive replies missing) \
                             and hil.on_link_loss = \"stop\"",
                            g.port(),
                            s.hil().map_or(0, |h| h.link_loss_periods)
                        ),
                    }
                    .into())
                }
            };
            periods += 1;
            if periods % 50 == 0 {
                write_report(report.as_deref(), &g);
            }
            Ok(Some(out))
        });
        write_report(report.as_deref(), &g);
        r
    })
}
