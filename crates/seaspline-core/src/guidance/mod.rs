//! From a map (or one ping) to a camera orientation command.
//!
//! - [`command`]: the spline command: the vehicle projected onto the filter's surface, the
//!   normal there as heading and tilt, with sigmas from the filter's covariance
//!   ([`SplineCommander`] holds the command's own state);
//! - [`dvl_local`]: the paper's baseline, the plane through one ping's hits, and its
//!   low-pass in time;
//! - [`online_plane`]: the plane spline that starts an online initialisation.
//!
//! Guidance reads the filter through its public methods only; the filter does not know it.

pub mod command;
pub mod dvl_local;
pub mod online_plane;

pub use command::{limit_learned_turn, orientation_from_normal, Orientation, SplineCommand, SplineCommander};
pub use dvl_local::{dvl_local_command, NormalLowPass};
pub use online_plane::plane_surface;
