//! planner-app
fn main() {}
