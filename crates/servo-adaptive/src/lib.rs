//! Adaptive visual servoing with an online least-squares Jacobian, and the APF baseline.
