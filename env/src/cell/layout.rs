//! Where things are in the cell: tables, cameras, the observe station and the
//! reach envelope. All in metres, world frame, z up; both table tops at z = 0.

use nalgebra::{Point3, Vector3};
use serde::{Deserialize, Serialize};

/// Which table.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Table {
    /// The table with the dense pile of novel objects.
    N,
    /// The sparse table of base objects where grasped objects are released.
    B,
}

/// Centre of the N-table top.
pub const N_TABLE: Point3<f32> = Point3::new(0.0, 0.0, 0.0);
/// Centre of the B-table top.
pub const B_TABLE: Point3<f32> = Point3::new(0.7, 0.0, 0.0);
/// Half extents of each table slab (its top is at z = 0).
pub const TABLE_HALF: Vector3<f32> = Vector3::new(0.3, 0.3, 0.05);
/// Inner half side of the tray on the N-table (its walls keep a pile in view and in reach).
pub const TRAY_HALF: f32 = 0.17;
/// Tray wall height and half thickness.
pub const TRAY_WALL_HEIGHT: f32 = 0.06;
pub const TRAY_WALL_HALF_THICKNESS: f32 = 0.006;
/// Height of the table cameras above the table top (looking straight down).
pub const CAMERA_HEIGHT: f32 = 0.45;
/// Far plane of the table cameras, metres: no depth pixel is beyond it.
pub const TABLE_CAMERA_FAR: f32 = 1.5;
/// The N-table cloud keeps points higher than this below the table top.
pub const CLOUD_FLOOR_MARGIN: f32 = 0.01;
/// Side of the square region piles are dropped over, centred on the N-table.
pub const PILE_REGION: f32 = 0.18;
/// Half side of the square region of the B-table that objects are scattered and released over.
pub const B_REGION_HALF: f32 = 0.13;
/// Where the TCP is held for the observe views.
pub const OBSERVE_TCP: Point3<f32> = Point3::new(0.35, 0.0, 0.40);
/// The close-up camera, looking along +y at the observe TCP.
pub const OBSERVE_CAMERA: Point3<f32> = Point3::new(0.35, -0.25, 0.39);
/// Focal length of the close-up camera at 256 px (the original's 229.45).
pub const OBSERVE_FOCAL_256: f32 = 229.45;
/// Radius of the hand region the support views look for the held object in, around the point
/// `HAND_REGION_OFFSET` beyond the TCP along the approach axis.
pub const HAND_REGION_RADIUS: f32 = 0.075;
pub const HAND_REGION_OFFSET: f32 = 0.025;
/// Where the gripper waits when it is not grasping (out of every camera's view).
pub const HOME_TCP: Point3<f32> = Point3::new(0.35, 0.6, 0.6);

/// The reach envelope of grasp poses on the N-table.
///
/// A grasp's TCP must lie within `±xy_half` of the N-table centre in x and y,
/// between `z_min` and `z_max` above its top, and its approach axis must be
/// within `max_tilt_deg` of straight down (the original rejected approaches
/// more than 80° from vertical). Release points must lie within `±release_half`
/// of the B-table centre. The `±xy_half` square is the inside of the N-table's
/// tray, whose walls stand `wall_height` above the table top: a finger that
/// comes down beyond it lower than that lands on or behind a wall.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ReachEnvelope {
    pub xy_half: f32,
    pub z_min: f32,
    pub z_max: f32,
    pub max_tilt_deg: f32,
    pub release_half: f32,
    #[serde(default = "tray_wall_height")]
    pub wall_height: f32,
}

fn tray_wall_height() -> f32 {
    TRAY_WALL_HEIGHT
}

impl Default for ReachEnvelope {
    fn default() -> Self {
        ReachEnvelope { xy_half: TRAY_HALF, z_min: 0.0, z_max: 0.3, max_tilt_deg: 80.0, release_half: B_REGION_HALF, wall_height: TRAY_WALL_HEIGHT }
    }
}
