//! The Foxglove view of a run: `run.mcap` in every run folder, and the live Foxglove
//! WebSocket of `runtime run --foxglove`. The one place where a period's row (and, live,
//! its [`Record`]) becomes messages, shared by both executors: `lab sim` writes
//! `run.mcap` from its rows ([`write_mcap`]), the supervisor feeds a [`Recorder`] with the
//! records it collects (never from inside the 50 Hz ring).
//!
//! Channels (Foxglove's well-known schemas, protobuf, where one fits; JSON otherwise):
//!
//! | topic | schema | per period |
//! |---|---|---|
//! | `/tf` | `foxglove.FrameTransforms`: `world` -> `robot`, `world` -> `reference` | yes |
//! | `/pose/robot`, `/pose/reference` | `foxglove.PoseInFrame` in `world` | yes |
//! | `/scene` | `foxglove.SceneUpdate`: obstacles (radius, inflated radius), the reference path, robot and reference markers | at the start, then every second |
//! | `/scene/driven` | `foxglove.SceneUpdate`: the driven path (entities of 50 periods each) | yes |
//! | `/commands` | JSON `{nominal, safe, applied}`, each `{v_mps, w_radps}` | yes |
//! | `/barriers` | JSON `{h, clearance_m, h_min, active, infeasible, path, filter_pose, sensor_margin_m}` (the pose the rows were built at: the pose observer's estimate under sensor noise) | yes |
//! | `/controller` | JSON `{rho, s, err_x_m, err_y_m, err_theta_rad}` | yes |
//! | `/live` | JSON: latencies (ns), fault, command source, faults so far, wall stamps | yes (live runs only) |
//!
//! Log times are the run's simulated time (`t_s`, from 0); `/live` also carries the wall
//! stamps (the plant's CLOCK_MONOTONIC publish stamp and the Unix time the supervisor got
//! the record). The config is an MCAP attachment (`config.toml`) and the run's identity
//! MCAP metadata (`run`).

use anyhow::{Context as _, Result};
use asmc_cbf::config::Scenario;
use asmc_cbf::log::LogRow;
use asmc_cbf::msg::Record;
use foxglove::schemas::{
    ArrowPrimitive, Color, FrameTransform, FrameTransforms, LinePrimitive, Point3, Pose,
    PoseInFrame, Quaternion, SceneEntity, SceneUpdate, Timestamp, Vector3,
};
use foxglove::{
    Channel, Context, McapAttachment, McapWriter, McapWriterHandle, RawChannel, Schema,
    WebSocketServerHandle,
};
use serde_json::json;
use std::borrow::Cow;
use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::net::SocketAddr;
use std::path::Path;
use std::sync::Arc;

/// The recording's file name in a run folder.
pub const MCAP_FILE: &str = "run.mcap";

/// Topics.
pub mod topic {
    pub const TF: &str = "/tf";
    pub const ROBOT: &str = "/pose/robot";
    pub const REFERENCE: &str = "/pose/reference";
    pub const SCENE: &str = "/scene";
    pub const DRIVEN: &str = "/scene/driven";
    pub const COMMANDS: &str = "/commands";
    pub const BARRIERS: &str = "/barriers";
    pub const CONTROLLER: &str = "/controller";
    pub const LIVE: &str = "/live";
    /// The channels with one message per period, in every run.
    pub const PER_PERIOD: [&str; 7] =
        [TF, ROBOT, REFERENCE, DRIVEN, COMMANDS, BARRIERS, CONTROLLER];
}

/// Frames.
pub const WORLD: &str = "world";
pub const ROBOT_FRAME: &str = "robot";
pub const REFERENCE_FRAME: &str = "reference";

/// Periods per driven-path entity, and between two `/scene` messages.
const CHUNK: u64 = 50;

// The JSON schemas keep to what Foxglove Studio's `jsonschema` reader parses (checked with
// Studio 1.48.0, docs/foxglove/screenshot.sh): one plain `type` per field, nested objects
// written out, no `$ref` and no `["integer", "null"]`; a field it cannot parse drops the
// whole topic from the viewer. `the_json_schemas_are_ones_foxglove_parses` keeps them so.
const COMMANDS_SCHEMA: &str = r##"{"type":"object","properties":{"nominal":{"type":"object","properties":{"v_mps":{"type":"number"},"w_radps":{"type":"number"}}},"safe":{"type":"object","properties":{"v_mps":{"type":"number"},"w_radps":{"type":"number"}}},"applied":{"type":"object","properties":{"v_mps":{"type":"number"},"w_radps":{"type":"number"}}}}}"##;
const BARRIERS_SCHEMA: &str = r##"{"type":"object","properties":{"h":{"type":"array","items":{"type":"number"}},"clearance_m":{"type":"array","items":{"type":"number"}},"h_min":{"type":"number"},"active":{"type":"boolean"},"infeasible":{"type":"boolean"},"path":{"type":"string"},"filter_pose":{"type":"object","properties":{"x_m":{"type":"number"},"y_m":{"type":"number"},"theta_rad":{"type":"number"}}},"sensor_margin_m":{"type":"number"}}}"##;
const CONTROLLER_SCHEMA: &str = r##"{"type":"object","properties":{"rho":{"type":"array","items":{"type":"number"}},"s":{"type":"array","items":{"type":"number"}},"err_x_m":{"type":"number"},"err_y_m":{"type":"number"},"err_theta_rad":{"type":"number"}}}"##;
const LIVE_SCHEMA: &str = r##"{"type":"object","properties":{"seq":{"type":"integer"},"fault":{"type":"string"},"command":{"type":"string"},"faults_total":{"type":"integer"},"e2e_ns":{"type":"integer"},"plant_to_controller_ns":{"type":"integer"},"controller_to_cbf_ns":{"type":"integer"},"cbf_to_plant_ns":{"type":"integer"},"controller_compute_ns":{"type":"integer"},"cbf_compute_ns":{"type":"integer"},"plant_compute_ns":{"type":"integer"},"tick_overshoot_ns":{"type":"integer"},"stamp_ns":{"type":"integer"},"wall_unix_ns":{"type":"integer"}}}"##;

/// Simulated time `t_s` as log time, ns (negative or NaN: 0).
fn log_ns(t_s: f64) -> u64 {
    (t_s * 1e9).round().max(0.0) as u64
}

fn stamp(ns: u64) -> Timestamp {
    Timestamp::new((ns / 1_000_000_000) as u32, (ns % 1_000_000_000) as u32)
}

fn yaw(theta: f64) -> Quaternion {
    Quaternion {
        x: 0.0,
        y: 0.0,
        z: (theta / 2.0).sin(),
        w: (theta / 2.0).cos(),
    }
}

fn pose(x: f64, y: f64, theta: f64) -> Pose {
    Pose {
        position: Some(Vector3 { x, y, z: 0.0 }),
        orientation: Some(yaw(theta)),
    }
}

fn color(r: f64, g: f64, b: f64, a: f64) -> Color {
    Color { r, g, b, a }
}

fn line(
    kind: foxglove::schemas::line_primitive::Type,
    points: Vec<Point3>,
    c: Color,
) -> LinePrimitive {
    LinePrimitive {
        r#type: kind as i32,
        pose: Some(pose(0.0, 0.0, 0.0)),
        thickness: 2.0,
        scale_invariant: true,
        points,
        color: Some(c),
        ..Default::default()
    }
}

fn circle(cx: f64, cy: f64, r: f64, c: Color) -> LinePrimitive {
    let points = (0..64)
        .map(|i| {
            let a = i as f64 * std::f64::consts::TAU / 64.0;
            Point3 {
                x: cx + r * a.cos(),
                y: cy + r * a.sin(),
                z: 0.0,
            }
        })
        .collect();
    line(foxglove::schemas::line_primitive::Type::LineLoop, points, c)
}

fn entity(id: &str, frame: &str, t_ns: u64) -> SceneEntity {
    SceneEntity {
        timestamp: Some(stamp(t_ns)),
        frame_id: frame.into(),
        id: id.into(),
        frame_locked: frame != WORLD,
        ..Default::default()
    }
}

fn arrow(length: f64, c: Color) -> ArrowPrimitive {
    ArrowPrimitive {
        pose: Some(pose(0.0, 0.0, 0.0)),
        shaft_length: length * 0.7,
        shaft_diameter: length * 0.08,
        head_length: length * 0.3,
        head_diameter: length * 0.2,
        color: Some(c),
    }
}

/// The static scene: each obstacle at its radius (red) and at the radius the filter
/// keeps the robot centre from (`radius + cbf.margin_m + sensor margin`, orange), the
/// reference path (grey; the shaped one in blue when the config shapes it), and markers
/// locked to the robot and the reference frames.
pub fn scene(s: &Scenario, t_ns: u64) -> SceneUpdate {
    use foxglove::schemas::line_primitive::Type;
    let mut obstacles = entity("obstacles", WORLD, t_ns);
    for o in s.obstacles() {
        obstacles.lines.push(circle(
            o.center_x_m,
            o.center_y_m,
            o.radius_m,
            color(0.9, 0.1, 0.1, 1.0),
        ));
        let inflated = o.radius_m + s.cbf().margin_m + s.robust().settled_margin_m();
        obstacles.lines.push(circle(
            o.center_x_m,
            o.center_y_m,
            inflated,
            color(1.0, 0.6, 0.0, 0.8),
        ));
    }
    let sample_path = |f: &dyn Fn(f64) -> (f64, f64)| -> Vec<Point3> {
        (0..=s.steps())
            .map(|k| {
                let (x, y) = f(k as f64 * s.dt_s());
                Point3 { x, y, z: 0.0 }
            })
            .collect()
    };
    let mut reference = entity("reference-path", WORLD, t_ns);
    reference.lines.push(line(
        Type::LineStrip,
        sample_path(&|t| {
            let r = s.reference().sample(t);
            (r.x_m, r.y_m)
        }),
        color(0.6, 0.6, 0.6, 1.0),
    ));
    if s.shaped().is_some() {
        reference.lines.push(line(
            Type::LineStrip,
            sample_path(&|t| {
                let r = s.tracked_sample(t);
                (r.x_m, r.y_m)
            }),
            color(0.2, 0.4, 1.0, 1.0),
        ));
    }
    let mut robot = entity("robot", ROBOT_FRAME, t_ns);
    robot.arrows.push(arrow(0.4, color(0.1, 0.7, 0.2, 1.0)));
    let mut refm = entity("reference", REFERENCE_FRAME, t_ns);
    refm.arrows.push(arrow(0.3, color(0.6, 0.6, 0.6, 1.0)));
    SceneUpdate {
        deletions: Vec::new(),
        entities: vec![obstacles, reference, robot, refm],
    }
}

fn json_channel(
    ctx: &Arc<Context>,
    topic: &str,
    name: &str,
    schema: &str,
) -> Result<Arc<RawChannel>> {
    ctx.channel_builder(topic)
        .message_encoding("json")
        .schema(Schema::new(name, "jsonschema", schema.as_bytes().to_vec()))
        .build_raw()
        .with_context(|| format!("creating the channel {topic}"))
}

/// One run's channels.
struct Channels {
    tf: Channel<FrameTransforms>,
    robot: Channel<PoseInFrame>,
    reference: Channel<PoseInFrame>,
    scene: Channel<SceneUpdate>,
    driven: Channel<SceneUpdate>,
    commands: Arc<RawChannel>,
    barriers: Arc<RawChannel>,
    controller: Arc<RawChannel>,
    live: Option<Arc<RawChannel>>,
}

impl Channels {
    fn new(ctx: &Arc<Context>, live: bool) -> Result<Self> {
        Ok(Channels {
            tf: ctx.channel_builder(topic::TF).build(),
            robot: ctx.channel_builder(topic::ROBOT).build(),
            reference: ctx.channel_builder(topic::REFERENCE).build(),
            scene: ctx.channel_builder(topic::SCENE).build(),
            driven: ctx.channel_builder(topic::DRIVEN).build(),
            commands: json_channel(ctx, topic::COMMANDS, "asmc_cbf.Commands", COMMANDS_SCHEMA)?,
            barriers: json_channel(ctx, topic::BARRIERS, "asmc_cbf.Barriers", BARRIERS_SCHEMA)?,
            controller: json_channel(
                ctx,
                topic::CONTROLLER,
                "asmc_cbf.Controller",
                CONTROLLER_SCHEMA,
            )?,
            live: if live {
                Some(json_channel(
                    ctx,
                    topic::LIVE,
                    "asmc_cbf.Live",
                    LIVE_SCHEMA,
                )?)
            } else {
                None
            },
        })
    }
}

/// The `/live` message of a record: its latencies (as in `live.csv`; left out when the
/// command never arrived, since the schema has no null), fault, command source and wall
/// stamps.
pub fn live_json(r: &Record, wall_unix_ns: u64) -> serde_json::Value {
    let s = &r.stamps;
    let hop = |a: u64, b: u64| (a != 0 && b >= a).then(|| b - a);
    let fresh = r.plant_recv_ns != 0;
    let mut v = json!({
        "seq": r.seq,
        "fault": r.fault().as_str(),
        "command": r.source().as_str(),
        "faults_total": r.faults_total,
        "e2e_ns": hop(s.state_pub_ns, r.plant_recv_ns),
        "plant_to_controller_ns": hop(s.state_pub_ns, s.ctrl_recv_ns),
        "controller_to_cbf_ns": hop(s.ctrl_pub_ns, s.cbf_recv_ns),
        "cbf_to_plant_ns": hop(s.cbf_pub_ns, r.plant_recv_ns),
        "controller_compute_ns": fresh.then_some(s.ctrl_compute_ns),
        "cbf_compute_ns": fresh.then_some(s.cbf_compute_ns),
        "plant_compute_ns": r.plant_compute_ns,
        "tick_overshoot_ns": r.tick_overshoot_ns,
        "stamp_ns": r.stamp_ns,
        "wall_unix_ns": wall_unix_ns,
    });
    if let Some(fields) = v.as_object_mut() {
        fields.retain(|_, x| !x.is_null());
    }
    v
}

fn cmd(c: &asmc_cbf::geometry::Command) -> serde_json::Value {
    json!({"v_mps": c.v_mps, "w_radps": c.w_radps})
}

/// The `/commands` message of a row.
pub fn commands_json(row: &LogRow) -> serde_json::Value {
    json!({"nominal": cmd(&row.u_nom), "safe": cmd(&row.u_safe), "applied": cmd(&row.u_applied)})
}

/// The `/barriers` message of a row.
pub fn barriers_json(row: &LogRow) -> serde_json::Value {
    let h = row.h();
    json!({
        "h": h,
        "clearance_m": row.clearance(),
        "h_min": h.iter().copied().fold(f64::INFINITY, f64::min),
        "active": row.filter_active,
        "infeasible": row.filter_infeasible,
        "path": row.filter_path.as_str(),
        "filter_pose": {
            "x_m": row.filter_pose.x_m,
            "y_m": row.filter_pose.y_m,
            "theta_rad": row.filter_pose.theta_rad,
        },
        "sensor_margin_m": row.sensor_margin_m,
    })
}

/// The `/controller` message of a row.
pub fn controller_json(row: &LogRow) -> serde_json::Value {
    json!({
        "rho": row.rho,
        "s": row.s,
        "err_x_m": row.err_x_m,
        "err_y_m": row.err_y_m,
        "err_theta_rad": row.err_theta_rad,
    })
}

fn log_json(ch: &RawChannel, v: &serde_json::Value, t_ns: u64) {
    // Serialising a `Value` cannot fail.
    let bytes = serde_json::to_vec(v).unwrap_or_default();
    ch.log_with_meta(&bytes, foxglove::PartialMetadata::with_log_time(t_ns));
}

/// Where a run's messages go: `run.mcap` always, a live Foxglove WebSocket when asked.
/// Each period is converted once and logged to every sink of the run's own
/// [`Context`] (so parallel runs never mix).
pub struct Recorder {
    ctx: Arc<Context>,
    ch: Channels,
    mcap: Option<McapWriterHandle<BufWriter<File>>>,
    ws: Option<WebSocketServerHandle>,
    scene: SceneUpdate,
    /// The driven path of the current chunk of [`CHUNK`] periods.
    driven: Vec<Point3>,
    chunk: u64,
    periods: u64,
}

impl Recorder {
    /// Create `path` (replacing it) with the scenario's config attached; `live` adds the
    /// `/live` channel. `executor` (`lab` or `live`) goes into the metadata.
    pub fn create(path: &Path, s: &Scenario, executor: &str) -> Result<Self> {
        let live = executor == "live";
        let ctx = Context::new();
        let file = File::create(path).with_context(|| format!("creating {}", path.display()))?;
        let mcap = McapWriter::new()
            .context(&ctx)
            .create(BufWriter::new(file))
            .with_context(|| format!("starting the MCAP writer of {}", path.display()))?;
        let toml = s.to_toml();
        mcap.attach(&McapAttachment {
            log_time: 0,
            create_time: 0,
            name: crate::report::CONFIG_FILE.into(),
            media_type: "application/toml".into(),
            data: Cow::Borrowed(toml.as_bytes()),
        })
        .with_context(|| format!("attaching the config to {}", path.display()))?;
        let meta: BTreeMap<String, String> = [
            ("name", s.name().to_string()),
            ("controller", s.controller().to_string()),
            ("seed", s.seed().to_string()),
            ("rate_hz", s.rate_hz().to_string()),
            ("steps", s.steps().to_string()),
            ("executor", executor.to_string()),
            ("clock", format!("{:?}", s.live().clock).to_lowercase()),
        ]
        .into_iter()
        .map(|(k, v)| (k.to_string(), v))
        .collect();
        mcap.write_metadata("run", meta)
            .with_context(|| format!("writing the metadata of {}", path.display()))?;
        let ch = Channels::new(&ctx, live)?;
        let scene = scene(s, 0);
        ch.scene.log_with_time(&scene, 0u64);
        Ok(Recorder {
            ctx,
            ch,
            mcap: Some(mcap),
            ws: None,
            scene,
            driven: Vec::new(),
            chunk: 0,
            periods: 0,
        })
    }

    /// Serve the run on a Foxglove WebSocket at `addr` (port 0: any free port); returns
    /// the port. A client that cannot keep up loses messages; the run never waits for it.
    pub fn serve(&mut self, addr: SocketAddr, run_name: &str) -> Result<u16> {
        let ws = self
            .ctx
            .websocket_server()
            .name(format!("asmc-cbf {run_name}"))
            .bind(addr.ip().to_string(), addr.port())
            .capabilities([foxglove::websocket::Capability::Time])
            .start_blocking()
            .with_context(|| format!("starting the Foxglove WebSocket server on {addr}"))?;
        let port = ws.port();
        self.ws = Some(ws);
        Ok(port)
    }

    /// Clients connected to the live server.
    pub fn clients(&self) -> usize {
        self.ws.as_ref().map_or(0, |w| w.client_count())
    }

    /// Log one period: its row, and for a live run its record (latencies, faults) with the
    /// wall time the supervisor got it.
    pub fn period(&mut self, row: &LogRow, live: Option<(&Record, u64)>) {
        let t = log_ns(row.t_s);
        let ts = Some(stamp(t));
        let p = &row.pose;
        let transform = |child: &str, x: f64, y: f64, th: f64| FrameTransform {
            timestamp: ts,
            parent_frame_id: WORLD.into(),
            child_frame_id: child.into(),
            translation: Some(Vector3 { x, y, z: 0.0 }),
            rotation: Some(yaw(th)),
        };
        self.ch.tf.log_with_time(
            &FrameTransforms {
                transforms: vec![
                    transform(ROBOT_FRAME, p.x_m, p.y_m, p.theta_rad),
                    transform(REFERENCE_FRAME, row.xd_m, row.yd_m, row.thd_rad),
                ],
            },
            t,
        );
        let in_world = |ps: Pose| PoseInFrame {
            timestamp: ts,
            frame_id: WORLD.into(),
            pose: Some(ps),
        };
        self.ch
            .robot
            .log_with_time(&in_world(pose(p.x_m, p.y_m, p.theta_rad)), t);
        self.ch
            .reference
            .log_with_time(&in_world(pose(row.xd_m, row.yd_m, row.thd_rad)), t);
        self.driven_path(row, t);
        log_json(&self.ch.commands, &commands_json(row), t);
        log_json(&self.ch.barriers, &barriers_json(row), t);
        log_json(&self.ch.controller, &controller_json(row), t);
        if let (Some(ch), Some((r, wall))) = (&self.ch.live, live) {
            log_json(ch, &live_json(r, wall), t);
        }
        if let Some(ws) = &self.ws {
            ws.broadcast_time(t);
        }
        self.periods += 1;
        // The scene again every second, for viewers that joined late or seek.
        if self.periods % CHUNK == 0 {
            for e in &mut self.scene.entities {
                e.timestamp = ts;
            }
            self.ch.scene.log_with_time(&self.scene, t);
        }
    }

    /// The driven path as entities of [`CHUNK`] periods (`driven-0`, `driven-1`, ...):
    /// each period replaces its chunk's entity, so a message stays small and the panel
    /// keeps the whole path.
    fn driven_path(&mut self, row: &LogRow, t: u64) {
        let chunk = row.seq / CHUNK;
        if chunk != self.chunk {
            // Start the new chunk at the last point, so the path has no gap.
            let last = self.driven.last().copied();
            self.driven.clear();
            self.driven.extend(last);
            self.chunk = chunk;
        }
        self.driven.push(Point3 {
            x: row.pose.x_m,
            y: row.pose.y_m,
            z: 0.0,
        });
        let mut e = entity(&format!("driven-{chunk}"), WORLD, t);
        e.lines.push(line(
            foxglove::schemas::line_primitive::Type::LineStrip,
            self.driven.clone(),
            color(0.1, 0.7, 0.2, 1.0),
        ));
        self.ch.driven.log_with_time(
            &SceneUpdate {
                deletions: Vec::new(),
                entities: vec![e],
            },
            t,
        );
    }

    /// Stop the live server (clients are disconnected) and close `run.mcap`.
    pub fn finish(mut self) -> Result<()> {
        if let Some(ws) = self.ws.take() {
            ws.stop().wait_blocking();
        }
        if let Some(m) = self.mcap.take() {
            m.close().context("closing run.mcap")?;
        }
        Ok(())
    }
}

/// Write `run.mcap` of a lab run from its rows.
pub fn write_mcap(path: &Path, s: &Scenario, rows: &[LogRow]) -> Result<()> {
    let mut rec = Recorder::create(path, s, "lab")?;
    for row in rows {
        rec.period(row, None);
    }
    rec.finish()
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::Value;

    /// A fresh command's record: every stamp set, in order.
    fn fresh_record() -> Record {
        Record {
            plant_recv_ns: 6,
            stamps: asmc_cbf::msg::Stamps {
                state_pub_ns: 1,
                ctrl_recv_ns: 2,
                ctrl_pub_ns: 3,
                cbf_recv_ns: 4,
                cbf_pub_ns: 5,
                ..Default::default()
            },
            ..Default::default()
        }
    }

    /// The committed layout (`docs/foxglove/layout.json`) names only topics this module
    /// writes, and every plotted field exists in that topic's message.
    #[test]
    fn the_layout_plots_fields_the_messages_have() {
        let layout: Value =
            serde_json::from_str(include_str!("../../docs/foxglove/layout.json")).unwrap();
        let p = asmc_cbf::geometry::Pose::default();
        let mut row = LogRow::new(0, 0.0, p, p, &Default::default());
        row.n_obstacles = 1;
        let rec = fresh_record();
        let samples: BTreeMap<&str, Value> = [
            (topic::COMMANDS, commands_json(&row)),
            (topic::BARRIERS, barriers_json(&row)),
            (topic::CONTROLLER, controller_json(&row)),
            (topic::LIVE, live_json(&rec, 1)),
        ]
        .into_iter()
        .collect();
        let mut plotted = 0;
        let panels = layout["configById"].as_object().unwrap();
        for (id, cfg) in panels {
            for p in cfg["paths"].as_array().into_iter().flatten() {
                let path = p["value"].as_str().unwrap();
                let (topic, field) = path.split_once('.').unwrap();
                let msg = samples
                    .get(topic)
                    .unwrap_or_else(|| panic!("{id}: {topic} is not a JSON topic"));
                let mut v = msg;
                for part in field.split('.') {
                    let (name, index) = match part.split_once('[') {
                        Some((n, i)) => {
                            (n, Some(i.trim_end_matches(']').parse::<usize>().unwrap()))
                        }
                        None => (part, None),
                    };
                    v = &v[name];
                    if let Some(i) = index {
                        v = &v[i];
                    }
                }
                assert!(v.is_number(), "{id}: {path} is not a number in {msg}");
                plotted += 1;
            }
            for t in cfg["topics"]
                .as_object()
                .into_iter()
                .flatten()
                .map(|(t, _)| t)
            {
                assert!(
                    [topic::SCENE, topic::DRIVEN, topic::ROBOT, topic::REFERENCE]
                        .contains(&t.as_str()),
                    "{id}: {t}"
                );
            }
        }
        assert!(plotted >= 8, "{plotted} plotted fields");
        assert!(panels.keys().any(|k| k.starts_with("3D!")));
    }

    /// Checks `v` against `schema` in the subset of JSON Schema that Foxglove Studio's
    /// `jsonschema` reader parses: one `type` string per field, objects written out (no
    /// `$ref`), arrays of one item type. Returns what does not fit.
    fn misfits(schema: &Value, v: &Value, at: &str) -> Vec<String> {
        let mut out = Vec::new();
        let ty = schema["type"].as_str().unwrap_or_default();
        let fits = match ty {
            "object" => v.is_object(),
            "array" => v.is_array(),
            "number" => v.is_number(),
            "integer" => v.is_u64() || v.is_i64(),
            "boolean" => v.is_boolean(),
            "string" => v.is_string(),
            _ => {
                out.push(format!(
                    "{at}: type {} is not one Foxglove parses",
                    schema["type"]
                ));
                return out;
            }
        };
        if !fits {
            out.push(format!("{at}: {v} is not {ty}"));
        }
        if ty == "object" {
            let props = &schema["properties"];
            for (k, x) in v.as_object().into_iter().flatten() {
                match props.get(k) {
                    Some(p) => out.extend(misfits(p, x, &format!("{at}.{k}"))),
                    None => out.push(format!("{at}.{k}: not in the schema")),
                }
            }
        }
        for (i, x) in v.as_array().into_iter().flatten().enumerate() {
            out.extend(misfits(&schema["items"], x, &format!("{at}[{i}]")));
        }
        out
    }

    /// Regression: Studio 1.48.0 dropped `/commands` ("Unsupported type undefined for
    /// nominal": its schema used `$ref`) and would drop `/live` (`["integer", "null"]`).
    /// Each JSON topic's schema is in the subset it parses and its messages fit it,
    /// including a period whose command never arrived.
    #[test]
    fn the_json_schemas_are_ones_foxglove_parses() {
        let p = asmc_cbf::geometry::Pose::default();
        let mut row = LogRow::new(0, 0.0, p, p, &Default::default());
        row.n_obstacles = 2;
        let fresh = fresh_record();
        let missed = Record::default();
        let cases = [
            (COMMANDS_SCHEMA, commands_json(&row)),
            (BARRIERS_SCHEMA, barriers_json(&row)),
            (CONTROLLER_SCHEMA, controller_json(&row)),
            (LIVE_SCHEMA, live_json(&fresh, 1)),
            (LIVE_SCHEMA, live_json(&missed, 1)),
        ];
        for (schema, msg) in &cases {
            assert!(!schema.contains("$ref"), "{schema}");
            let schema: Value = serde_json::from_str(schema).unwrap();
            let bad = misfits(&schema, msg, "");
            assert!(bad.is_empty(), "{bad:?}");
        }
        assert!(cases[3].1["e2e_ns"].is_u64());
        assert!(cases[4].1.get("e2e_ns").is_none(), "{}", cases[4].1);
    }
}

/// A minimal Foxglove WebSocket client (protocol `foxglove.sdk.v1`): it subscribes to
/// every advertised channel and counts what arrives. `runtime bench --foxglove` runs it
/// as the connected viewer; the system tests use it to check the live server.
pub mod client {
    use anyhow::{anyhow, bail, Context as _, Result};
    use serde_json::{json, Value};
    use std::collections::BTreeMap;
    use std::net::{SocketAddr, TcpStream};
    use std::time::Duration;
    use tungstenite::client::IntoClientRequest as _;
    use tungstenite::Message;

    /// What a client saw.
    #[derive(Debug, Default, Clone)]
    pub struct Seen {
        /// Advertised channels: topic -> schema name.
        pub channels: BTreeMap<String, String>,
        /// Log times (ns) of the messages received, per topic, in arrival order.
        pub log_ns: BTreeMap<String, Vec<u64>>,
        /// Payload bytes received.
        pub bytes: u64,
    }

    impl Seen {
        /// Messages received on `topic`.
        pub fn count(&self, topic: &str) -> usize {
            self.log_ns.get(topic).map_or(0, Vec::len)
        }
    }

    /// A connected, subscribing client.
    pub struct Client {
        ws: tungstenite::WebSocket<TcpStream>,
        /// Channel id -> topic; subscription id = channel id.
        topics: BTreeMap<u64, String>,
        pub seen: Seen,
    }

    impl Client {
        /// Connect to `addr` (read timeout `poll`, so [`Self::poll`] returns).
        pub fn connect(addr: SocketAddr, poll: Duration) -> Result<Client> {
            let tcp = TcpStream::connect(addr).with_context(|| format!("connecting to {addr}"))?;
            tcp.set_read_timeout(Some(poll))?;
            let mut req = format!("ws://{addr}").into_client_request()?;
            req.headers_mut()
                .insert("Sec-WebSocket-Protocol", "foxglove.sdk.v1".parse()?);
            let (ws, _) = tungstenite::client(req, tcp)
                .map_err(|e| anyhow!("WebSocket handshake with {addr}: {e}"))?;
            Ok(Client {
                ws,
                topics: BTreeMap::new(),
                seen: Seen::default(),
            })
        }

        /// Read one server message (waiting at most the read timeout): subscribe to
        /// advertised channels, count messages. `Ok(false)` when the server closed the
        /// connection.
        pub fn poll(&mut self) -> Result<bool> {
            match self.ws.read() {
                Ok(Message::Text(t)) => self.on_text(t.as_str())?,
                Ok(Message::Binary(b)) => self.on_binary(&b),
                Ok(Message::Close(_)) => return Ok(false),
                Ok(_) => {}
                Err(tungstenite::Error::Io(e))
                    if matches!(
                        e.kind(),
                        std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                    ) => {}
                Err(tungstenite::Error::ConnectionClosed | tungstenite::Error::AlreadyClosed) => {
                    return Ok(false)
                }
                Err(tungstenite::Error::Protocol(_)) => return Ok(false),
                Err(e) => bail!("reading the WebSocket: {e}"),
            }
            Ok(true)
        }

        fn on_text(&mut self, t: &str) -> Result<()> {
            let v: Value = serde_json::from_str(t).context("a server message that is not JSON")?;
            if v["op"] != "advertise" {
                return Ok(());
            }
            let mut subs = Vec::new();
            for c in v["channels"].as_array().into_iter().flatten() {
                let (Some(id), Some(topic)) = (c["id"].as_u64(), c["topic"].as_str()) else {
                    continue;
                };
                let schema = c["schemaName"].as_str().unwrap_or_default();
                self.seen.channels.insert(topic.into(), schema.into());
                self.topics.insert(id, topic.into());
                subs.push(json!({"id": id, "channelId": id}));
            }
            let msg = json!({"op": "subscribe", "subscriptions": subs}).to_string();
            self.ws
                .send(Message::text(msg))
                .context("sending subscribe")?;
            Ok(())
        }

        /// Connect to `addr` as soon as it listens and watch until the server closes
        /// or `stop` is set; what was seen (also when the server never came up).
        pub fn watch(addr: SocketAddr, stop: &std::sync::atomic::AtomicBool) -> Seen {
            use std::sync::atomic::Ordering;
            while !stop.load(Ordering::SeqCst) {
                let Ok(mut c) = Client::connect(addr, Duration::from_millis(50)) else {
                    std::thread::sleep(Duration::from_millis(20));
                    continue;
                };
                while !stop.load(Ordering::SeqCst) && c.poll().unwrap_or(false) {}
                return c.seen;
            }
            Seen::default()
        }

        /// `0x01`, subscription id (u32 LE), log time (u64 LE), payload.
        fn on_binary(&mut self, b: &[u8]) {
            if b.len() < 13 || b[0] != 1 {
                return;
            }
            let sub = u32::from_le_bytes([b[1], b[2], b[3], b[4]]) as u64;
            let mut t = [0u8; 8];
            t.copy_from_slice(&b[5..13]);
            if let Some(topic) = self.topics.get(&sub) {
                self.seen
                    .log_ns
                    .entry(topic.clone())
                    .or_default()
                    .push(u64::from_le_bytes(t));
                self.seen.bytes += (b.len() - 13) as u64;
            }
        }
    }
}
