//! Simulation of the truth the filter never sees: exact ray casting on a regular height
//! grid ([`grid`]: simulated DVL beams and camera rays) and pinhole rendering of that grid
//! with a procedural seafloor texture ([`render`]).

pub mod grid;
pub mod render;
