//! The B-spline terrain surface and the geometry on it.
//!
//! - [`knots`]: knot vectors, Greville abscissae, control points per extent;
//! - [`basis`]: basis functions and derivatives (NURBS Book A2.1, A2.3);
//! - [`surface`]: the tensor-product surface (paper eq. 1), derivatives, normals, the local
//!   basis of the filter's measurement row;
//! - [`project`]: closest point on the surface (paper eqs. 10-14);
//! - [`intersect`]: first hit of a ray (predicted DVL ranges);
//! - [`fit`]: least-squares fits to a DEM grid or scattered points (paper sec. 4.2).

pub mod basis;
pub mod fit;
pub mod intersect;
pub mod knots;
pub mod project;
pub mod surface;

pub use surface::{SplineSurface, SurfaceError};
