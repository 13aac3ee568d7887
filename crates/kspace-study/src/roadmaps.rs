//! Roadmaps ready for queries: the metric a roadmap was built with
//! ([`AnyMetric`], loading and checking the learned model) and
//! [`load_roadmap`], which sets up a learned roadmap's insertion of
//! arbitrary states.

use std::path::Path;

use anyhow::{Result, bail};

use kspace_types::{Metric, Sample};
use lazy_prm::Roadmap;
use metric_image::{ImageMetric, JointMetric};
use metric_learned::LearnedMetric;

/// The metric a roadmap was built with, ready for queries.
pub enum AnyMetric {
    /// Eq. 5.
    Image(ImageMetric),
    /// Encoders (benchmark only).
    Joint(JointMetric),
    /// The network.
    Learned(Box<LearnedMetric>),
}

impl AnyMetric {
    /// As a trait object.
    pub fn as_dyn(&self) -> &dyn Metric<Sample> {
        match self {
            Self::Image(m) => m,
            Self::Joint(m) => m,
            Self::Learned(m) => m.as_ref(),
        }
    }

    /// The metric of `rm`, loading `model` for a learned roadmap and
    /// checking that it is the model the roadmap was built with.
    pub fn for_roadmap(rm: &Roadmap<Sample>, model: Option<&Path>) -> Result<Self> {
        match rm.metric_name() {
            "image" => Ok(Self::Image(ImageMetric)),
            "joint" => Ok(Self::Joint(JointMetric)),
            "learned" => {
                let Some(model) = model else {
                    bail!(
                        "this roadmap was built with the learned metric: pass its model with --model MODEL.pt"
                    );
                };
                let m = LearnedMetric::load(model, rm.n_keypoints())?;
                if let Some(expected) = rm.info().model_checksum
                    && expected != m.checksum()
                {
                    bail!(
                        "{} is not the model this roadmap was built with (checksum {:016x}, roadmap expects {expected:016x})",
                        model.display(),
                        m.checksum()
                    );
                }
                Ok(Self::Learned(Box::new(m)))
            }
            other => bail!("unknown metric {other:?} in the roadmap"),
        }
    }
}

/// Image-space candidates for joining an arbitrary start or goal to a
/// learned roadmap (its neighbours under the learned distance lie among
/// them; measured in `docs/benchmarks.md`).
pub const LEARNED_INSERTION_CANDIDATES: usize = 512;

/// Loads a roadmap, set up for queries: a learned roadmap's insertion
/// candidates, and everything the first query would otherwise build
/// ([`Roadmap::prepare_queries`]), so that it is as fast as the rest.
pub fn load_roadmap(path: &Path) -> Result<Roadmap<Sample>> {
    let mut rm = Roadmap::<Sample>::load(path)?;
    if rm.metric_name() == "learned" {
        rm.set_insertion_candidates(Some(LEARNED_INSERTION_CANDIDATES));
    }
    rm.prepare_queries();
    Ok(rm)
}
