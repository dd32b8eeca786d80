//! What every domain library uses: the seeded random generator.

pub mod rng;
