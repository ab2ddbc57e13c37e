//! seaspline-core: the numerical core of seaspline. Pure Rust, no Python.
//!
//! From a DVL ping to a camera command:
//! - [`geom`]: the world-frame vector type, beam hit points, least-squares planes;
//! - [`spline`]: tensor-product B-spline terrain surfaces (paper eq. 1), their knots and
//!   basis, closest-point projection (eqs. 10-14), ray intersection and DEM fits;
//! - [`filter`]: the spline Kalman filter (eqs. 5-9) and its settings;
//! - [`guidance`]: the orientation command from the filter's surface (sec. 3.3), the
//!   DVL-local baseline and the online-initialisation plane;
//! - [`sim`]: truth-terrain ray casting and camera rendering for the simulator;
//! - [`map`]: the unbounded map: the filter on a window that follows the vehicle over a
//!   tiled lattice of control points;
//! - [`io`]: instrument log readers (PD0).
//!
//! Dependencies run one way: geom <- spline <- filter <- guidance <- map; sim and io use geom
//! only.

// Index loops mirror the NURBS Book algorithms they implement; iterator chains would hide that.
#![allow(clippy::needless_range_loop)]
// `!(x > 0.0)` is deliberate throughout: it is true for NaN, which must fail validation.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

pub mod filter;
pub mod geom;
pub mod guidance;
pub mod io;
pub mod map;
pub mod sim;
pub mod spline;

pub use filter::{FilterConfig, FilterError, SplineTerrainFilter};
pub use geom::Vec3;
pub use guidance::{SplineCommand, SplineCommander};
pub use map::{Lattice, SplineTerrainMap};
pub use spline::{SplineSurface, SurfaceError};
