//! hexd's benches (`hexd bench …`): the paper's experiments, robustness, thermal and turning
//! runs, the fault campaign, timing benches and SVG plots. On top of everything but `app`.

// Six legs are six parallel fixed-size arrays (angles, targets, torques, phases): indexing them
// by leg number reads like the paper's equations, which iterator zips of four arrays do not.
#![allow(clippy::needless_range_loop)]

pub mod bench;
