//! Writes one episode's cycles into an MCAP file as they fly ([`Recorder::cycle`]).

use std::collections::BTreeMap;
use std::io::{Seek, Write};

use fsw::icd::{Channel, CommandSource, MAJOR_FRAME_US, NUM_CHANNELS};
use fsw::modes::Mode;
use serde_json::{json, Value};
use sim_harness::plant::{DebrisView, Plant};
use sim_harness::sil::{CycleView, EpisodeResult};
use sim_harness::ResetInfo;

use crate::scene::{self, stamp, VEHICLE};
use crate::schema::Schema;
use crate::ReplayError;

/// The replay's topics, in [`TOPICS`] order.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Topic {
    Tf,
    Scene,
    Lidar,
    CameraRgb,
    CameraDepth,
    Events,
    Gnc,
    Mode,
    Fdir,
    Vehicle,
}

/// The replay's topics, each with its schema, indexed by [`Topic`].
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
    /// Per channel, the kinds of the scheduled faults that hit it, named in its events.
    fault_kinds: [String; NUM_CHANNELS],
    messages: u64,
}

impl<W: Write + Seek> Recorder<W> {
    /// A file with every channel declared and the scene at the reset: every fragment's shape,
    /// the goal and its beacon, and the vehicle's and the fragments' poses at time 0.
    pub fn new(
        out: W,
        reset: &ResetInfo,
        plant: &Plant,
        success_radius_m: f32,
    ) -> Result<Self, ReplayError> {
        let options = mcap::WriteOptions::new().compression(None).profile("");
        let mut mcap = options.create(out)?;
        let mut channels = [0u16; TOPICS.len()];
        for (slot, (topic, schema)) in channels.iter_mut().zip(TOPICS) {
            let text = serde_json::to_vec(&schema.json())?;
            let id = mcap.add_schema(schema.name(), "jsonschema", &text)?;
            *slot = mcap.add_channel(id, topic, "json", &BTreeMap::new())?;
        }
        let fault_kinds = Channel::ALL.map(|c| {
            let kinds: Vec<&str> = reset
                .faults
                .iter()
                .filter(|f| f.components.iter().any(|k| k.channel == c))
                .map(|f| f.kind.name())
                .collect();
            kinds.join(", ")
        });
        let mut r = Recorder {
            mcap,
            channels,
            sequence: 0,
            path: vec![reset.start_m],
            views: Vec::new(),
            last_mode: None,
            last_latched: false,
            last_faulted: [false; NUM_CHANNELS],
            fault_kinds,
            messages: 0,
        };
        plant.debris_views(&mut r.views);
        let mut entities = scene::debris_entities(0, plant.debris(), &r.views);
        entities.extend(scene::goal_entities(0, reset.goal_m, success_radius_m));
        r.publish(
            Topic::Scene,
            0,
            &json!({ "deletions": [], "entities": entities }),
        )?;
        r.poses(0, plant)?;
        Ok(r)
    }

    /// The vehicle's and every fragment's pose at `time_ns`.
    fn poses(&mut self, time_ns: u64, plant: &Plant) -> Result<(), ReplayError> {
        plant.debris_views(&mut self.views);
        let mut transforms = vec![scene::transform(time_ns, VEHICLE, &plant.vehicle_pose())];
        for d in &self.views {
            let frame = scene::debris_frame(d.index);
            transforms.push(scene::transform(time_ns, &frame, &d.pose));
        }
        self.publish(Topic::Tf, time_ns, &json!({ "transforms": transforms }))
    }

    fn publish(&mut self, topic: Topic, time_ns: u64, message: &Value) -> Result<(), ReplayError> {
        let data = serde_json::to_vec(message)?;
        self.mcap.write_to_known_channel(
            &mcap::records::MessageHeader {
                channel_id: self.channels[topic as usize],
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
        self.publish(Topic::Events, time_ns, &m)
    }

    /// Writes one cycle: the frame the stack saw and its decision at the cycle's start, the
    /// poses after the step one cycle later.
    pub fn cycle(&mut self, v: &CycleView<'_>) -> Result<(), ReplayError> {
        let row = v.row;
        let t_ns = u64::from(row.cycle) * u64::from(MAJOR_FRAME_US) * 1_000;
        let after_ns = t_ns + u64::from(MAJOR_FRAME_US) * 1_000;
        self.poses(after_ns, v.plant)?;
        self.path.push(row.position_m);
        if row.cycle % TRAJECTORY_EVERY == 0 {
            let line = scene::trajectory_entity(after_ns, &self.path);
            self.publish(
                Topic::Scene,
                after_ns,
                &json!({ "deletions": [], "entities": [line] }),
            )?;
        }
        let vehicle = scene::vehicle_entity(t_ns, row.command.force);
        self.publish(
            Topic::Vehicle,
            t_ns,
            &json!({ "deletions": [], "entities": [vehicle] }),
        )?;

        let seen = v.seen;
        if seen.lidar_fresh && seen.lidar.valid {
            self.publish(Topic::Lidar, t_ns, &point_cloud(t_ns, &seen.lidar.points))?;
        }
        if seen.camera_fresh && seen.camera.valid {
            let (rgb, depth) = images(t_ns, &seen.camera)?;
            self.publish(Topic::CameraRgb, t_ns, &rgb)?;
            self.publish(Topic::CameraDepth, t_ns, &depth)?;
        }

        let f = row.command.force;
        let q = row.command.torque;
        self.publish(
            Topic::Gnc,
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
        let source = CommandSource::try_from(row.source).map_or("unknown", CommandSource::name);
        self.publish(
            Topic::Mode,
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
            Topic::Fdir,
            t_ns,
            &json!({ "score": row.score, "tau": row.tau, "latched": row.latched,
                "fault_active": row.fault_active, "channels": channels }),
        )?;
        self.events(t_ns, after_ns, v)
    }

    /// Fault onsets and clears per channel, mode changes and latch transitions as log entries.
    fn events(&mut self, t_ns: u64, after_ns: u64, v: &CycleView<'_>) -> Result<(), ReplayError> {
        let row = v.row;
        for c in Channel::ALL {
            let (was, now) = (self.last_faulted[c.index()], row.faulted[c.index()]);
            if was != now {
                let what = if now { "onset" } else { "cleared" };
                let kinds = self.fault_kinds[c.index()].clone();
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
        // The step's outcome shows in the poses after it.
        if row.collided {
            self.log(after_ns, ERROR, "collision".into())?;
        }
        if row.success {
            self.log(after_ns, INFO, "goal reached".into())?;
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
        // The whole path, its last points included.
        let line = scene::trajectory_entity(end_ns, &self.path);
        self.publish(
            Topic::Scene,
            end_ns,
            &json!({ "deletions": [], "entities": [line] }),
        )?;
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
    let colour = json!({ "timestamp": stamp(t_ns), "frame_id": VEHICLE,
        "data": base64::encode(&png_bytes), "format": "png" });
    let depth = json!({ "timestamp": stamp(t_ns), "frame_id": VEHICLE, "width": img.width,
        "height": img.height, "encoding": "16UC1", "step": img.width * 2,
        "data": base64::encode(&depth) });
    Ok((colour, depth))
}

fn dimension(n: usize) -> Result<u32, ReplayError> {
    u32::try_from(n).map_err(|_| ReplayError::Image(n))
}
