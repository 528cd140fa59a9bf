//! hexd's benches (`hexd bench …`): the paper's experiments, robustness, thermal and turning
//! runs, the fault campaign, timing benches and SVG plots. On top of everything but `app`.

pub mod bench;
