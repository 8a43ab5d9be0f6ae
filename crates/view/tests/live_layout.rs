//! The shipped Foxglove layout (`docs/foxglove/sightline-layout.json`) names what the live
//! view serves: its 3D panel shows the scene and the frames in the world frame, its image
//! panel a depth topic, its plots fields of the terms' schema.

use serde_json::Value;
use sightline_view::scene::{
    SCENE_TOPIC, TERMS_SCHEMA, TERMS_TOPIC, TF_TOPIC, camera_frame, depth_topic,
};

const LAYOUT: &str = include_str!("../../../docs/foxglove/sightline-layout.json");

/// The panel ids of a layout tree (a panel id, or a split of two).
fn panels(node: &Value, out: &mut Vec<String>) {
    match node {
        Value::String(id) => out.push(id.clone()),
        Value::Object(split) => {
            assert!(matches!(
                split["direction"].as_str(),
                Some("row" | "column")
            ));
            panels(&split["first"], out);
            panels(&split["second"], out);
        }
        other => panic!("not a layout node: {other}"),
    }
}

#[test]
fn the_shipped_layout_shows_what_the_view_serves() {
    let layout: Value = serde_json::from_str(LAYOUT).unwrap();
    let configs = layout["configById"].as_object().unwrap();
    let mut ids = Vec::new();
    panels(&layout["layout"], &mut ids);
    let mut ids_sorted = ids.clone();
    ids_sorted.sort();
    let mut configured: Vec<String> = configs.keys().cloned().collect();
    configured.sort();
    assert_eq!(
        ids_sorted, configured,
        "every panel placed, every placed panel configured"
    );

    let three_d = &configs["3D!sightline"];
    assert_eq!(three_d["followTf"], "world");
    for topic in [SCENE_TOPIC, TF_TOPIC] {
        assert_eq!(three_d["topics"][topic]["visible"], true, "{topic}");
    }
    assert!(three_d["transforms"][format!("frame:{}", camera_frame("wrist"))].is_object());

    assert_eq!(
        configs["Image!wrist-depth"]["imageMode"]["imageTopic"],
        depth_topic("wrist")
    );

    let schema: Value = serde_json::from_str(TERMS_SCHEMA).unwrap();
    let fields = schema["properties"].as_object().unwrap();
    let mut plotted = Vec::new();
    for (id, config) in configs.iter().filter(|(id, _)| id.starts_with("Plot!")) {
        for path in config["paths"].as_array().unwrap() {
            let value = path["value"].as_str().unwrap();
            let field = value
                .strip_prefix(&format!("{TERMS_TOPIC}."))
                .unwrap_or_else(|| panic!("{id} plots {value}, not the terms"));
            assert!(
                fields.contains_key(field),
                "{id}: {field} is in the terms' schema"
            );
            plotted.push(field.to_owned());
        }
    }
    for term in ["f_track", "f_occl", "f_col", "f_reach", "total"] {
        assert!(plotted.iter().any(|f| f == term), "{term} is plotted");
    }
}
