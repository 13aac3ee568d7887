//! Image-space obstacles inflated by a safety margin and swept-polygon edge collision checks.
