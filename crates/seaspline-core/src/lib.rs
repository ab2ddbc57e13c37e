//! seaspline-core: the numerical core of seaspline.
//!
//! Tensor-product B-spline terrain surfaces ([`surface`]), their basis ([`basis`]) and knot
//! vectors ([`knots`]), closest-point projection ([`project`], paper eqs. 10-14), ray
//! intersection ([`intersect`]) and least-squares DEM fits ([`fit`]). Pure Rust, no Python.

// Index loops mirror the NURBS Book algorithms they implement; iterator chains would hide that.
#![allow(clippy::needless_range_loop)]
// `!(x > 0.0)` is deliberate throughout: it is true for NaN, which must fail validation.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

pub mod basis;
pub mod camera;
pub mod command;
pub mod filter;
pub mod fit;
pub mod grid;
pub mod intersect;
pub mod knots;
pub mod pd0;
pub mod project;
pub mod surface;

pub use surface::{SplineSurface, Vec3};
