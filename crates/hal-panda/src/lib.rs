//! Simulated Franka Panda and camera (the default) and the real-hardware backends behind features.
