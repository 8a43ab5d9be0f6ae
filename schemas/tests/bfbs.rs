//! The embedded binary schemas: each is a FlatBuffers reflection schema (`reflection.fbs`'s
//! `Schema`, file identifier `BFBS`) whose root table is the message's, with the message's
//! file identifier; `bfbs::ALL` covers every message type and agrees with `WireMessage`.
//!
//! The reflection tables are read here by a small bounds-checked reader (the flatbuffers
//! crate has no reflection and its table access is `unsafe`): the root offset, vtables,
//! strings and vectors, as `reflection.fbs` lays them out.

use sightline_schemas::bfbs::{self, WireSchema};
use sightline_schemas::{
    AnyMessage, CameraInfo, DepthFrame, JointCommand, JointState, MarkerDetections, OccupancyMap,
    PlannerStatus, WireMessage, WorldState, golden,
};

/// `reflection.Schema`'s fields, by id.
const SCHEMA_OBJECTS: u16 = 0;
const SCHEMA_FILE_IDENT: u16 = 2;
const SCHEMA_ROOT_TABLE: u16 = 4;
/// `reflection.Object`'s and `reflection.Field`'s `name` and `Object.fields`.
const NAME: u16 = 0;
const OBJECT_FIELDS: u16 = 1;

struct Reader<'a>(&'a [u8]);

impl<'a> Reader<'a> {
    fn u16_at(&self, pos: usize) -> u16 {
        let b = self.0.get(pos..pos + 2).expect("u16 out of bounds");
        u16::from_le_bytes([b[0], b[1]])
    }

    fn u32_at(&self, pos: usize) -> u32 {
        let b = self.0.get(pos..pos + 4).expect("u32 out of bounds");
        u32::from_le_bytes([b[0], b[1], b[2], b[3]])
    }

    /// Follows the uoffset at `pos`.
    fn deref(&self, pos: usize) -> usize {
        let target = pos + self.u32_at(pos) as usize;
        assert!(target < self.0.len(), "offset at {pos} points outside");
        target
    }

    /// The position of field `id` of the table at `table`, if present.
    fn field(&self, table: usize, id: u16) -> Option<usize> {
        let soffset = self.u32_at(table) as i32;
        let vtable = usize::try_from(table as i64 - i64::from(soffset)).expect("vtable");
        let vtable_len = self.u16_at(vtable);
        let slot = 4 + 2 * id;
        if slot + 2 > vtable_len {
            return None;
        }
        let offset = self.u16_at(vtable + usize::from(slot));
        (offset != 0).then(|| table + usize::from(offset))
    }

    fn string(&self, pos: usize) -> &'a str {
        let at = self.deref(pos);
        let len = self.u32_at(at) as usize;
        let bytes = self
            .0
            .get(at + 4..at + 4 + len)
            .expect("string out of bounds");
        assert_eq!(self.0.get(at + 4 + len), Some(&0), "string not terminated");
        std::str::from_utf8(bytes).expect("string not UTF-8")
    }

    /// The tables of a vector of tables at `pos`.
    fn tables(&self, pos: usize) -> Vec<usize> {
        let at = self.deref(pos);
        let len = self.u32_at(at) as usize;
        (0..len).map(|i| self.deref(at + 4 + 4 * i)).collect()
    }
}

struct Parsed {
    file_ident: String,
    root_table: String,
    root_fields: Vec<String>,
    objects: Vec<String>,
}

fn parse(bfbs: &[u8]) -> Parsed {
    assert_eq!(bfbs.get(4..8), Some(&b"BFBS"[..]), "not a binary schema");
    let r = Reader(bfbs);
    let schema = r.deref(0);
    let objects: Vec<String> = r
        .tables(r.field(schema, SCHEMA_OBJECTS).expect("Schema.objects"))
        .into_iter()
        .map(|o| r.string(r.field(o, NAME).expect("Object.name")).to_owned())
        .collect();
    let root = r.deref(
        r.field(schema, SCHEMA_ROOT_TABLE)
            .expect("Schema.root_table"),
    );
    let root_fields = r
        .tables(r.field(root, OBJECT_FIELDS).expect("Object.fields"))
        .into_iter()
        .map(|f| r.string(r.field(f, NAME).expect("Field.name")).to_owned())
        .collect();
    Parsed {
        file_ident: r
            .string(
                r.field(schema, SCHEMA_FILE_IDENT)
                    .expect("Schema.file_ident"),
            )
            .to_owned(),
        root_table: r
            .string(r.field(root, NAME).expect("Object.name"))
            .to_owned(),
        root_fields,
        objects,
    }
}

#[test]
fn every_binary_schema_is_a_reflection_schema_of_its_root_table() {
    for schema in bfbs::ALL {
        let parsed = parse(schema.bfbs);
        assert_eq!(parsed.root_table, schema.name);
        assert_eq!(parsed.file_ident, schema.identifier, "{}", schema.name);
        assert!(parsed.objects.iter().any(|o| o == schema.name));
        // Every message starts with its header, and the header's table is described too.
        assert!(
            parsed.root_fields.iter().any(|f| f == "header"),
            "{}: {:?}",
            schema.name,
            parsed.root_fields
        );
        assert!(parsed.objects.iter().any(|o| o == "sightline.wire.Header"));
    }
}

#[test]
fn the_binary_schemas_describe_the_fields_added_to_planner_status() {
    let parsed = parse(bfbs::PLANNER_STATUS.bfbs);
    for field in [
        "world_from_camera_goal",
        "world_from_target",
        "newest_frame_age_ms",
    ] {
        assert!(parsed.root_fields.iter().any(|f| f == field), "{field}");
    }
    let parsed = parse(bfbs::OCCUPANCY_MAP.bfbs);
    assert!(parsed.objects.iter().any(|o| o == "sightline.wire.Voxel"));
    for field in [
        "voxel_size_m",
        "origin",
        "dims",
        "occupied",
        "occupied_total",
    ] {
        assert!(parsed.root_fields.iter().any(|f| f == field), "{field}");
    }
}

fn matches<M: WireMessage>(schema: Option<WireSchema>) {
    let schema = schema.unwrap_or_else(|| panic!("no schema for {}", M::NAME));
    assert_eq!(schema.identifier, M::IDENTIFIER);
    assert_eq!(schema.name, format!("sightline.wire.{}", M::NAME));
}

#[test]
fn every_message_type_has_its_schema() {
    let by_id = |id: &str| bfbs::schema_for_identifier(id.as_bytes());
    matches::<DepthFrame>(by_id(DepthFrame::IDENTIFIER));
    matches::<MarkerDetections>(by_id(MarkerDetections::IDENTIFIER));
    matches::<CameraInfo>(by_id(CameraInfo::IDENTIFIER));
    matches::<JointCommand>(by_id(JointCommand::IDENTIFIER));
    matches::<JointState>(by_id(JointState::IDENTIFIER));
    matches::<PlannerStatus>(by_id(PlannerStatus::IDENTIFIER));
    matches::<WorldState>(by_id(WorldState::IDENTIFIER));
    matches::<OccupancyMap>(by_id(OccupancyMap::IDENTIFIER));
    assert_eq!(bfbs::ALL.len(), 8);
    let mut ids: Vec<_> = bfbs::ALL.iter().map(|s| s.identifier).collect();
    ids.sort_unstable();
    ids.dedup();
    assert_eq!(ids.len(), bfbs::ALL.len(), "identifiers repeat");
}

#[test]
fn a_buffer_finds_its_schema_by_identifier() {
    for (name, bytes) in golden::all() {
        let schema = bfbs::schema_for_buffer(&bytes).unwrap_or_else(|| panic!("{name}"));
        let any = AnyMessage::decode(&bytes).unwrap();
        assert_eq!(schema.name, format!("sightline.wire.{}", any.type_name()));
    }
    assert!(bfbs::schema_for_identifier(b"BFBS").is_none());
    assert!(bfbs::schema_for_identifier(b"SLD").is_none());
    assert!(bfbs::schema_for_buffer(b"short").is_none());
    assert!(bfbs::schema_for_buffer(b"\0\0\0\0XXXXmore").is_none());
}
