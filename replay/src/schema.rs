//! The JSON Schemas of the replay's channels (MCAP schema encoding `jsonschema`, message
//! encoding `json`). The `foxglove.*` ones are named and shaped as Foxglove's well-known message
//! types, so its 3-D, Image, Log, Plot and State Transitions panels read them without set-up;
//! each lists only the fields this export writes. The `aeronav.*` ones are the flight software's
//! own telemetry, plotted field by field.

use serde_json::{json, Map, Value};

/// One schema of the replay: its MCAP name and its JSON Schema.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Schema {
    /// `foxglove.FrameTransforms`: the vehicle's and every fragment's pose in `world`.
    FrameTransforms,
    /// `foxglove.SceneUpdate`: debris shapes, goal and beacon, trajectory, commanded force.
    SceneUpdate,
    /// `foxglove.PointCloud`: one LiDAR sweep's returns in the vehicle frame.
    PointCloud,
    /// `foxglove.CompressedImage`: a camera frame's colour, PNG.
    CompressedImage,
    /// `foxglove.RawImage`: a camera frame's depth, `16UC1` in millimetres.
    RawImage,
    /// `foxglove.Log`: fault onsets and clears, mode changes, latch events, the outcome.
    Log,
    /// `aeronav.Gnc`: the guarded command and the guidance figures of one cycle.
    Gnc,
    /// `aeronav.Mode`: the mode and the command's source (a string field for State Transitions).
    Mode,
    /// `aeronav.Fdir`: the overall anomaly score against τ, and each channel's against its own.
    Fdir,
}

impl Schema {
    /// The schema's name in the file.
    pub const fn name(self) -> &'static str {
        match self {
            Schema::FrameTransforms => "foxglove.FrameTransforms",
            Schema::SceneUpdate => "foxglove.SceneUpdate",
            Schema::PointCloud => "foxglove.PointCloud",
            Schema::CompressedImage => "foxglove.CompressedImage",
            Schema::RawImage => "foxglove.RawImage",
            Schema::Log => "foxglove.Log",
            Schema::Gnc => "aeronav.Gnc",
            Schema::Mode => "aeronav.Mode",
            Schema::Fdir => "aeronav.Fdir",
        }
    }

    /// The JSON Schema.
    pub fn json(self) -> Value {
        let mut schema = match self {
            Schema::FrameTransforms => object(&[(
                "transforms",
                array(object(&[
                    ("timestamp", time()),
                    ("parent_frame_id", string()),
                    ("child_frame_id", string()),
                    ("translation", vector3()),
                    ("rotation", quaternion()),
                ])),
            )]),
            Schema::SceneUpdate => object(&[
                (
                    "deletions",
                    array(object(&[
                        ("timestamp", time()),
                        ("type", integer()),
                        ("id", string()),
                    ])),
                ),
                ("entities", array(scene_entity())),
            ]),
            Schema::PointCloud => object(&[
                ("timestamp", time()),
                ("frame_id", string()),
                ("pose", pose()),
                ("point_stride", integer()),
                (
                    "fields",
                    array(object(&[
                        ("name", string()),
                        ("offset", integer()),
                        ("type", integer()),
                    ])),
                ),
                ("data", bytes()),
            ]),
            Schema::CompressedImage => object(&[
                ("timestamp", time()),
                ("frame_id", string()),
                ("data", bytes()),
                ("format", string()),
            ]),
            Schema::RawImage => object(&[
                ("timestamp", time()),
                ("frame_id", string()),
                ("width", integer()),
                ("height", integer()),
                ("encoding", string()),
                ("step", integer()),
                ("data", bytes()),
            ]),
            Schema::Log => object(&[
                ("timestamp", time()),
                ("level", integer()),
                ("message", string()),
                ("name", string()),
                ("file", string()),
                ("line", integer()),
            ]),
            Schema::Gnc => object(&[
                ("cycle", integer()),
                ("force", vector3()),
                ("torque", vector3()),
                ("distance_to_goal_m", number()),
                ("clearance_m", number()),
                ("nav_error_m", number()),
                ("nav_valid", boolean()),
                ("obstacles", integer()),
                ("reward", number()),
                ("policy_status", integer()),
                ("mpc_status", integer()),
            ]),
            Schema::Mode => object(&[
                ("mode", string()),
                ("source", string()),
                ("latched", boolean()),
            ]),
            Schema::Fdir => {
                let channel = object(&[
                    ("score", number()),
                    ("tau", number()),
                    ("faulted", boolean()),
                ]);
                let channels: Vec<(&str, Value)> = fsw::icd::Channel::ALL
                    .iter()
                    .map(|c| (c.name(), channel.clone()))
                    .collect();
                object(&[
                    ("score", number()),
                    ("tau", number()),
                    ("latched", boolean()),
                    ("fault_active", boolean()),
                    ("channels", object(&channels)),
                ])
            }
        };
        if let Value::Object(m) = &mut schema {
            m.insert("title".into(), Value::String(self.name().into()));
        }
        schema
    }
}

fn object(properties: &[(&str, Value)]) -> Value {
    let props: Map<String, Value> = properties
        .iter()
        .map(|(k, v)| ((*k).to_string(), v.clone()))
        .collect();
    json!({ "type": "object", "properties": props })
}

fn array(items: Value) -> Value {
    json!({ "type": "array", "items": items })
}

fn number() -> Value {
    json!({ "type": "number" })
}

fn integer() -> Value {
    json!({ "type": "integer" })
}

fn string() -> Value {
    json!({ "type": "string" })
}

fn boolean() -> Value {
    json!({ "type": "boolean" })
}

/// Foxglove's JSON encoding carries byte arrays as base64 text.
fn bytes() -> Value {
    json!({ "type": "string", "contentEncoding": "base64" })
}

fn time() -> Value {
    object(&[("sec", integer()), ("nsec", integer())])
}

fn vector3() -> Value {
    object(&[("x", number()), ("y", number()), ("z", number())])
}

fn quaternion() -> Value {
    object(&[
        ("x", number()),
        ("y", number()),
        ("z", number()),
        ("w", number()),
    ])
}

fn color() -> Value {
    object(&[
        ("r", number()),
        ("g", number()),
        ("b", number()),
        ("a", number()),
    ])
}

fn pose() -> Value {
    object(&[("position", vector3()), ("orientation", quaternion())])
}

fn scene_entity() -> Value {
    let shape = object(&[("pose", pose()), ("size", vector3()), ("color", color())]);
    object(&[
        ("timestamp", time()),
        ("frame_id", string()),
        ("id", string()),
        ("lifetime", time()),
        ("frame_locked", boolean()),
        ("spheres", array(shape.clone())),
        ("cubes", array(shape)),
        (
            "arrows",
            array(object(&[
                ("pose", pose()),
                ("shaft_length", number()),
                ("shaft_diameter", number()),
                ("head_length", number()),
                ("head_diameter", number()),
                ("color", color()),
            ])),
        ),
        (
            "lines",
            array(object(&[
                ("type", integer()),
                ("pose", pose()),
                ("thickness", number()),
                ("scale_invariant", boolean()),
                ("points", array(vector3())),
                ("color", color()),
            ])),
        ),
        (
            "triangles",
            array(object(&[
                ("pose", pose()),
                ("points", array(vector3())),
                ("color", color()),
                ("indices", array(integer())),
            ])),
        ),
    ])
}
