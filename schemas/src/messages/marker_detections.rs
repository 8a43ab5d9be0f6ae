use flatbuffers::FlatBufferBuilder;
use nalgebra::Isometry3;

use super::{WireMessage, wire_enum};

use crate::error::WireError;
use crate::fb;
use crate::types::Header;
use crate::validate::{self, Check, pose_to_fb};

wire_enum! {
    /// The fiducial family a marker belongs to.
    MarkerFamily => fb::MarkerFamily {
        AprilTag36h11,
        ArucoDict4x4_50,
        ArucoDict5x5_100,
        /// Decided from simulator geometry, with no image involved.
        SimulatedGeometric,
    }
}

/// One detected marker.
#[derive(Debug, Clone, PartialEq)]
pub struct Marker {
    pub id: u32,
    pub family: MarkerFamily,
    /// The four corners in the image (x, y) in pixels, in the family's corner order.
    pub corners_px: [[f64; 2]; 4],
    pub camera_from_marker: Isometry3<f64>,
    pub reprojection_error_px: f64,
}

/// Every marker one camera saw in one image, and the fused target pose if any.
#[derive(Debug, Clone, PartialEq)]
pub struct MarkerDetections {
    pub header: Header,
    pub camera_id: String,
    pub markers: Vec<Marker>,
    /// The target pose fused from the markers, when the target was found.
    pub camera_from_target: Option<Isometry3<f64>>,
    /// Time the detector took, in microseconds.
    pub detect_us: f32,
}

impl MarkerDetections {
    /// Most markers accepted in one message.
    pub const MAX_MARKERS: usize = 256;
}

impl WireMessage for MarkerDetections {
    const NAME: &'static str = "MarkerDetections";
    const IDENTIFIER: &'static str = fb::MARKER_DETECTIONS_IDENTIFIER;
    const MAX_BYTES: usize = 1 << 20;

    fn write(&self, fbb: &mut FlatBufferBuilder<'_>) {
        let header = self.header.write(fbb);
        let camera_id = fbb.create_string(&self.camera_id);
        let markers: Vec<_> = self
            .markers
            .iter()
            .map(|marker| {
                let corners: Vec<fb::Point2> = marker
                    .corners_px
                    .iter()
                    .map(|c| fb::Point2::new(c[0], c[1]))
                    .collect();
                let corners = fbb.create_vector(&corners);
                let pose = pose_to_fb(&marker.camera_from_marker);
                fb::Marker::create(
                    fbb,
                    &fb::MarkerArgs {
                        id: marker.id,
                        family: marker.family.to_fb(),
                        corners: Some(corners),
                        camera_from_marker: Some(&pose),
                        reprojection_error_px: marker.reprojection_error_px,
                    },
                )
            })
            .collect();
        let markers = fbb.create_vector(&markers);
        let target = self.camera_from_target.as_ref().map(pose_to_fb);
        let root = fb::MarkerDetections::create(
            fbb,
            &fb::MarkerDetectionsArgs {
                header: Some(header),
                camera_id: Some(camera_id),
                markers: Some(markers),
                target_found: target.is_some(),
                camera_from_target: target.as_ref(),
                detect_us: self.detect_us,
            },
        );
        fb::finish_marker_detections_buffer(fbb, root);
    }

    fn decode(buf: &[u8]) -> Result<Self, WireError> {
        let check = Check {
            message: Self::NAME,
        };
        let m = validate::root::<fb::MarkerDetections>(
            Self::NAME,
            Self::IDENTIFIER,
            Self::MAX_BYTES,
            buf,
        )?;
        let mut markers = Vec::new();
        if let Some(list) = m.markers() {
            check.max_len("markers", list.len(), Self::MAX_MARKERS)?;
            for (i, marker) in list.iter().enumerate() {
                let field = |name: &str| format!("markers[{i}].{name}");
                let corners = check.required(&field("corners"), marker.corners())?;
                if corners.len() != 4 {
                    return Err(check.invalid(
                        field("corners"),
                        format!("has {} corners, not 4", corners.len()),
                    ));
                }
                let mut corners_px = [[0.0; 2]; 4];
                for (j, c) in corners.iter().enumerate() {
                    corners_px[j] = [
                        check.finite(&format!("markers[{i}].corners[{j}].x"), c.x())?,
                        check.finite(&format!("markers[{i}].corners[{j}].y"), c.y())?,
                    ];
                }
                markers.push(Marker {
                    id: marker.id(),
                    family: MarkerFamily::from_fb(check, &field("family"), marker.family())?,
                    corners_px,
                    camera_from_marker: check.pose(
                        &field("camera_from_marker"),
                        check
                            .required(&field("camera_from_marker"), marker.camera_from_marker())?,
                    )?,
                    reprojection_error_px: check.non_negative(
                        &field("reprojection_error_px"),
                        marker.reprojection_error_px(),
                    )?,
                });
            }
        }
        let camera_from_target = if m.target_found() {
            let pose = check.required("camera_from_target", m.camera_from_target())?;
            Some(check.pose("camera_from_target", pose)?)
        } else {
            None
        };
        Ok(Self {
            header: Header::read(check, m.header())?,
            camera_id: check.id("camera_id", m.camera_id())?,
            markers,
            camera_from_target,
            detect_us: check.non_negative_f32("detect_us", m.detect_us())?,
        })
    }
}
