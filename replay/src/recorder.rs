//! Writes one episode's cycles into an MCAP file as they fly ([`Recorder::cycle`]).

use std::collections::BTreeMap;
use std::io::{Seek, Write};

use fsw::icd::{Channel, CommandSource, MAJOR_FRAME_US, NUM_CHANNELS};
use fsw::modes::Mode;
use serde_json::{json, Value};
use sim_harness::plant::DebrisView;
use sim_harness::sil::{CycleView, EpisodeResult};
use sim_harness::ResetInfo;

use crate::scene::{self, stamp, VEHICLE};
use crate::schema::Schema;
use crate::ReplayError;

/// The replay's topics, each with its schema.
pub const TOPICS: [(&str, Schema); 10] = [
    ("/tf", Schema::FrameTransforms),
    ("/scene", Schema::SceneUpdate),
    ("/lidar", Schema::PointCloud),
    ("/camera/rgb", Schema::CompressedImage),
    ("/camera/depth", Schema::RawImage),
    ("/events", Schema::Log),
    ("/gnc", Schema::Gnc),
    ("/mode", Schema::Mode),
    ("/fdir", Schema::Fdir),
    ("/vehicle", Schema::SceneUpdate),
];

/// The name of the metadata record that describes the episode.
pub const METADATA: &str = "aeronav.episode";

/// The path is redrawn every this many cycles (0.5 s): redrawing it every cycle would grow the
/// file with the square of the episode's length.
const TRAJECTORY_EVERY: u32 = 10;

/// `foxglove.Log` levels.
const INFO: u8 = 2;
const WARNING: u8 = 3;
const ERROR: u8 = 4;

/// An episode being written.
pub struct Recorder<W: Write + Seek> {
    mcap: mcap::Writer<W>,
    channels: [u16; TOPICS.len()],
    sequence: u32,
    path: Vec<[f32; 3]>,
    views: Vec<DebrisView>,
    last_mode: Option<Mode>,
    last_latched: bool,
    last_faulted: [bool; NUM_CHANNELS],
    goal_m: [f32; 3],
    success_radius_m: f32,
    /// The kinds of the scheduled faults, named in the events.
    fault_kinds: String,
    messages: u64,
}

impl<W: Write + Seek> Recorder<W> {
    /// A file with every channel declared.
    pub fn new(out: W, reset: &ResetInfo, success_radius_m: f32) -> Result<Self, ReplayError> {
        let options = mcap::WriteOptions::new().compression(None).profile("");
        let mut mcap = options.create(out)?;
        let mut channels = [0u16; TOPICS.len()];
        for (slot, (topic, schema)) in channels.iter_mut().zip(TOPICS) {
            let text = serde_json::to_vec(&schema.json())?;
            let id = mcap.add_schema(schema.name(), "jsonschema", &text)?;
            *slot = mcap.add_channel(id, topic, "json", &BTreeMap::new())?;
        }
        let fault_kinds = reset
            .faults
            .iter()
            .map(|f| f.kind.name())
            .collect::<Vec<_>>()
            .join(", ");
        Ok(Recorder {
            mcap,
            channels,
            sequence: 0,
            path: Vec::new(),
            views: Vec::new(),
            last_mode: None,
            last_latched: false,
            last_faulted: [false; NUM_CHANNELS],
            goal_m: reset.goal_m,
            success_radius_m,
            fault_kinds,
            messages: 0,
        })
    }

    fn publish(&mut self, topic: usize, time_ns: u64, message: &Value) -> Result<(), ReplayError> {
        let data = serde_json::to_vec(message)?;
        self.mcap.write_to_known_channel(
            &mcap::records::MessageHeader {
                channel_id: self.channels[topic],
                sequence: self.sequence,
                log_time: time_ns,
                publish_time: time_ns,
            },
            &data,
        )?;
        self.sequence = self.sequence.wrapping_add(1);
        self.messages += 1;
        Ok(())
    }

    fn log(&mut self, time_ns: u64, level: u8, message: String) -> Result<(), ReplayError> {
        let m = json!({ "timestamp": stamp(time_ns), "level": level, "message": message,
            "name": "aeronav", "file": "", "line": 0 });
        self.publish(5, time_ns, &m)
    }

    /// Writes one cycle: the frame the stack saw and its decision at the cycle's start, the
    /// poses after the step one cycle later.
    pub fn cycle(&mut self, v: &CycleView<'_>) -> Result<(), ReplayError> {
        let row = v.row;
        let t_ns = u64::from(row.cycle) * u64::from(MAJOR_FRAME_US) * 1_000;
        let after_ns = t_ns + u64::from(MAJOR_FRAME_US) * 1_000;
        v.plant.debris_views(&mut self.views);
        if row.cycle == 0 {
            let mut entities = scene::debris_entities(t_ns, v.plant.debris(), &self.views);
            entities.extend(scene::goal_entities(
                t_ns,
                self.goal_m,
                self.success_radius_m,
            ));
            self.publish(1, t_ns, &json!({ "deletions": [], "entities": entities }))?;
        }

        let mut transforms = vec![scene::transform(after_ns, VEHICLE, &v.plant.vehicle_pose())];
        for d in &self.views {
            transforms.push(scene::transform(
                after_ns,
                &scene::debris_frame(d.index),
                &d.pose,
            ));
        }
        self.publish(0, after_ns, &json!({ "transforms": transforms }))?;
        self.path.push(row.position_m);
        if row.cycle % TRAJECTORY_EVERY == 0 {
            let line = scene::trajectory_entity(after_ns, &self.path);
            self.publish(1, after_ns, &json!({ "deletions": [], "entities": [line] }))?;
        }
        let vehicle = scene::vehicle_entity(t_ns, row.command.force);
        self.publish(9, t_ns, &json!({ "deletions": [], "entities": [vehicle] }))?;

        let seen = v.seen;
        if seen.lidar_fresh && seen.lidar.valid {
            self.publish(2, t_ns, &point_cloud(t_ns, &seen.lidar.points))?;
        }
        if seen.camera_fresh && seen.camera.valid {
            let (rgb, depth) = images(t_ns, &seen.camera)?;
            self.publish(3, t_ns, &rgb)?;
            self.publish(4, t_ns, &depth)?;
        }

        let f = row.command.force;
        let q = row.command.torque;
        self.publish(
            6,
            t_ns,
            &json!({
                "cycle": row.cycle,
                "force": { "x": f[0], "y": f[1], "z": f[2] },
                "torque": { "x": q[0], "y": q[1], "z": q[2] },
                "distance_to_goal_m": row.distance_m,
                "clearance_m": row.clearance_m,
                "nav_error_m": row.nav_error_m,
                "nav_valid": row.nav_valid,
                "obstacles": row.obstacles,
                "reward": row.reward,
                "policy_status": row.policy_status,
                "mpc_status": row.mpc_status,
            }),
        )?;
        let source = CommandSource::from_code(row.source).map_or("unknown", CommandSource::name);
        self.publish(
            7,
            t_ns,
            &json!({ "mode": row.mode.name(), "source": source, "latched": row.latched }),
        )?;
        let channel_tau = *v.core.config().latch.channel_tau();
        let channels: serde_json::Map<String, Value> = Channel::ALL
            .iter()
            .map(|c| {
                let k = c.index();
                let entry = json!({ "score": row.channel_scores[k], "tau": channel_tau[k],
                    "faulted": row.faulted[k] });
                (c.name().to_string(), entry)
            })
            .collect();
        self.publish(
            8,
            t_ns,
            &json!({ "score": row.score, "tau": row.tau, "latched": row.latched,
                "fault_active": row.fault_active, "channels": channels }),
        )?;
        self.events(t_ns, v)
    }

    /// Fault onsets and clears per channel, mode changes and latch transitions as log entries.
    fn events(&mut self, t_ns: u64, v: &CycleView<'_>) -> Result<(), ReplayError> {
        let row = v.row;
        for c in Channel::ALL {
            let (was, now) = (self.last_faulted[c.index()], row.faulted[c.index()]);
            if was != now {
                let what = if now { "onset" } else { "cleared" };
                let kinds = self.fault_kinds.clone();
                self.log(
                    t_ns,
                    WARNING,
                    format!("fault {what} on {} ({kinds})", c.name()),
                )?;
            }
        }
        self.last_faulted = row.faulted;
        if self.last_mode != Some(row.mode) {
            let from = self.last_mode.map_or("-", Mode::name);
            self.log(t_ns, INFO, format!("mode {from} -> {}", row.mode.name()))?;
            self.last_mode = Some(row.mode);
        }
        if self.last_latched != row.latched {
            let what = if row.latched { "latched" } else { "released" };
            self.log(
                t_ns,
                WARNING,
                format!(
                    "fault latch {what} (score {:.2}, tau {:.2})",
                    row.score, row.tau
                ),
            )?;
            self.last_latched = row.latched;
        }
        if row.collided {
            self.log(t_ns, ERROR, "collision".into())?;
        }
        if row.success {
            self.log(t_ns, INFO, "goal reached".into())?;
        }
        Ok(())
    }

    /// Closes the file with the outcome as its last event and `header` (with the outcome added)
    /// as the `aeronav.episode` metadata record; the number of messages written.
    pub fn finish(
        mut self,
        mut header: BTreeMap<String, String>,
        episode: &EpisodeResult,
    ) -> Result<u64, ReplayError> {
        let end_ns = episode.rows.len() as u64 * u64::from(MAJOR_FRAME_US) * 1_000;
        let outcome = episode.outcome.name();
        self.log(
            end_ns,
            INFO,
            format!(
                "episode over: {outcome}, reward {:.1}",
                episode.total_reward
            ),
        )?;
        header.insert("outcome".into(), outcome.into());
        header.insert("cycles".into(), episode.rows.len().to_string());
        header.insert("total_reward".into(), format!("{}", episode.total_reward));
        self.mcap.write_metadata(&mcap::records::Metadata {
            name: METADATA.into(),
            metadata: header,
        })?;
        self.mcap.finish()?;
        Ok(self.messages)
    }
}

/// A LiDAR sweep's returns (body frame) as x, y, z float32 points.
fn point_cloud(t_ns: u64, points: &[[f32; 3]]) -> Value {
    let mut data = Vec::with_capacity(points.len() * 12);
    for p in points {
        for x in p {
            data.extend_from_slice(&x.to_le_bytes());
        }
    }
    // Foxglove's NumericType FLOAT32 is 7.
    let field = |name: &str, offset: u32| json!({ "name": name, "offset": offset, "type": 7 });
    json!({
        "timestamp": stamp(t_ns),
        "frame_id": VEHICLE,
        "pose": { "position": { "x": 0.0, "y": 0.0, "z": 0.0 },
                  "orientation": { "x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0 } },
        "point_stride": 12,
        "fields": [field("x", 0), field("y", 4), field("z", 8)],
        "data": base64::encode(&data),
    })
}

/// The RGB-D frame as a PNG colour image and a `16UC1` depth image in millimetres (0: no
/// return; 65.535 m at most, past the camera's range).
fn images(t_ns: u64, img: &stack::RgbdImage) -> Result<(Value, Value), ReplayError> {
    let mut rgb = Vec::with_capacity(img.pixels.len() * 3);
    let mut depth = Vec::with_capacity(img.pixels.len() * 2);
    for p in &img.pixels {
        for c in &p[..3] {
            // RGB in [0, 1]; the cast saturates and maps NaN to 0.
            rgb.push((c * 255.0).round() as u8);
        }
        depth.extend_from_slice(&((p[3] * 1000.0).round() as u16).to_le_bytes());
    }
    let mut png_bytes = Vec::new();
    {
        let (w, h) = (dimension(img.width)?, dimension(img.height)?);
        let mut encoder = png::Encoder::new(&mut png_bytes, w, h);
        encoder.set_color(png::ColorType::Rgb);
        encoder.set_depth(png::BitDepth::Eight);
        let mut writer = encoder.write_header().map_err(ReplayError::Png)?;
        writer.write_image_data(&rgb).map_err(ReplayError::Png)?;
    }
    let colour = json!({ "timestamp": stamp(t_ns), "frame_id": "camera",
        "data": base64::encode(&png_bytes), "format": "png" });
    let depth = json!({ "timestamp": stamp(t_ns), "frame_id": "camera", "width": img.width,
        "height": img.height, "encoding": "16UC1", "step": img.width * 2,
        "data": base64::encode(&depth) });
    Ok((colour, depth))
}

fn dimension(n: usize) -> Result<u32, ReplayError> {
    u32::try_from(n).map_err(|_| ReplayError::Image(n))
}
