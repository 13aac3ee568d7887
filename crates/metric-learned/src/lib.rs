//! The learned distance: TorchScript inference via tch, batched, with exact and fast k-nearest.
