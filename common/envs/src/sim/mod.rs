//! Physics and rendering shared by the tasks: rapier scenes, block shapes, a ray-cast
//! pinhole camera and heightmaps.

pub mod appearance;
pub mod arm;
pub mod background;
pub mod camera;
pub mod generated;
pub mod gripper;
pub mod heightmap;
pub mod panda_arm;
pub mod ray_scene;
pub mod scene;
pub mod shapes;

pub use camera::{Camera, RgbdFrame};
pub use heightmap::Heightmap;
pub use scene::Scene;
pub use shapes::BlockShape;
