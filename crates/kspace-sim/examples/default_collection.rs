//! Collects the default dataset on the simulator and prints its size, the
//! time it took, what was dropped and how many training pairs it gives.
//!
//! ```sh
//! cargo run --release -p kspace-sim --example default_collection
//! ```

use sampler_dataset::{DatasetSummary, PairConfig, training_pairs};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let started = std::time::Instant::now();
    let (ds, drops) = kspace_sim::panda::SimCollect::default().run(|_, _| {})?;
    println!(
        "collected in {:.1} s; dropped {drops:?}",
        started.elapsed().as_secs_f64()
    );
    print!("{}", DatasetSummary::of(&ds));
    let pairs = training_pairs(&ds, &PairConfig::default())?;
    println!("training pairs {}", pairs.len());
    Ok(())
}
