//! The learned distance: predicted joint displacement between image states.
pub use tch;
