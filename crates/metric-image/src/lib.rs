//! Image-space (eq. 5) and joint-space metrics with exact and HNSW k-nearest neighbours.
