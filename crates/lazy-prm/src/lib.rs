//! A generic lazy PRM on petgraph: k-nearest roadmaps, lazy A* queries, persistence.
