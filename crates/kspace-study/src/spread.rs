//! The spread over trainings: the same study with the learned distance
//! trained once a training seed, each figure's values side by side with
//! their range, mean and standard deviation ([`Spread`]).
//!
//! A model trained again with another seed (or on a machine whose
//! libtorch splits its sums otherwise) is another model, so the learned
//! roadmap's figures are a draw from the training, not a constant. This is
//! how far they move.

use serde::Serialize;

use crate::ablation::{self, Comparison, GroupComparison};
use crate::paper::{Group, Method, Study};
use crate::stats::Rate;

/// One training's study.
#[derive(Debug, Clone, Serialize, schemars::JsonSchema)]
pub struct SpreadRow {
    /// The training seed (the split, the shuffles and the first weights).
    pub training_seed: u64,
    /// The model file's checksum (its card's `model_checksum`).
    pub model_checksum: String,
    /// The best validation loss of its training.
    pub best_val_loss: f64,
    /// The learned and image roadmaps' successes per group.
    pub groups: Vec<GroupComparison>,
    /// Over all the groups' trials.
    pub all: Comparison,
    /// The joint-space roadmap's successes in Tables IV-V (obstacle-free
    /// and single-obstacle trials): like the image roadmap's, they do not
    /// depend on the model, so they are the same in every row.
    pub joint_tables_4_5: Rate,
    /// Table II's learned over joint-space mean path length.
    pub table2_learned_over_joint: f64,
    /// Its study's wall time, seconds.
    pub secs: f64,
}

impl SpreadRow {
    /// The row of `study`, run with the model of `training_seed`.
    pub fn of(training_seed: u64, model_checksum: &str, best_val_loss: f64, study: &Study) -> Self {
        let (groups, all) = ablation::compare(study);
        let joint = [Group::ObstacleFree, Group::Obstacles]
            .into_iter()
            .filter_map(|g| study.cell(g, Method::Joint))
            .fold((0, 0), |(s, t), c| {
                (s + c.control.successes, t + c.control.trials)
            });
        Self {
            training_seed,
            model_checksum: model_checksum.to_owned(),
            best_val_loss,
            groups,
            all,
            joint_tables_4_5: Rate::wilson(joint.0, joint.1),
            table2_learned_over_joint: study.table2.learned_over_joint,
            secs: study.meta.secs,
        }
    }

    /// The successes of the learned (`true`) or image roadmap over the
    /// groups `which`, and their trials.
    fn successes(&self, which: &[Group], learned: bool) -> (usize, usize) {
        self.groups
            .iter()
            .filter(|g| which.contains(&g.group))
            .map(|g| {
                if learned {
                    g.rates.learned
                } else {
                    g.rates.image
                }
            })
            .fold((0, 0), |(s, t), r| (s + r.successes, t + r.trials))
    }

    /// The trials of `group` the learned (`true`) or image roadmap planned.
    fn planned(&self, group: Group, learned: bool) -> usize {
        self.groups
            .iter()
            .filter(|g| g.group == group)
            .map(|g| {
                if learned {
                    g.rates.learned_planned
                } else {
                    g.rates.image_planned
                }
            })
            .sum()
    }
}

/// One figure over the trainings.
#[derive(Debug, Clone, Serialize, schemars::JsonSchema)]
pub struct FigureSpread {
    /// What it is.
    pub figure: String,
    /// Its value in each row, in the rows' order.
    pub values: Vec<f64>,
    /// Of how many trials each count is (0 for a figure that is no count).
    pub of: usize,
    /// The smallest value.
    pub min: f64,
    /// The largest.
    pub max: f64,
    /// The mean.
    pub mean: f64,
    /// The sample standard deviation (0 for one row).
    pub sd: f64,
}

impl FigureSpread {
    /// `values`' range, mean and sample standard deviation.
    pub fn of(figure: &str, values: Vec<f64>, of: usize) -> Self {
        let n = values.len() as f64;
        let mean = values.iter().sum::<f64>() / n;
        let sd = if values.len() > 1 {
            (values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt()
        } else {
            0.0
        };
        Self {
            figure: figure.to_owned(),
            min: values.iter().copied().fold(f64::INFINITY, f64::min),
            max: values.iter().copied().fold(f64::NEG_INFINITY, f64::max),
            mean,
            sd,
            values,
            of,
        }
    }
}

/// The spread: `spread.json`.
#[derive(Debug, Clone, Serialize, schemars::JsonSchema)]
pub struct Spread {
    /// The study's seeds (the same trials in every row).
    pub seeds: Vec<u64>,
    /// One row a training.
    pub rows: Vec<SpreadRow>,
    /// The figures over the rows.
    pub figures: Vec<FigureSpread>,
}

impl Spread {
    /// The spread of `rows` (at least one) over the study's `seeds`.
    pub fn new(seeds: Vec<u64>, rows: Vec<SpreadRow>) -> Self {
        let tables_4_5 = [Group::ObstacleFree, Group::Obstacles];
        let count = |name: &str, f: &dyn Fn(&SpreadRow) -> (usize, usize)| {
            let of = rows.first().map_or(0, |r| f(r).1);
            FigureSpread::of(name, rows.iter().map(|r| f(r).0 as f64).collect(), of)
        };
        let multi = |r: &SpreadRow| r.successes(&[Group::Multi], true).1;
        let figures = vec![
            count("Tables IV-V: learned successes", &|r| {
                r.successes(&tables_4_5, true)
            }),
            count("Tables IV-V: image successes", &|r| {
                r.successes(&tables_4_5, false)
            }),
            count("Tables IV-V: joint-space successes", &|r| {
                (r.joint_tables_4_5.successes, r.joint_tables_4_5.trials)
            }),
            count("Table VI: learned planned", &|r| {
                (r.planned(Group::Multi, true), multi(r))
            }),
            count("Table VI: image planned", &|r| {
                (r.planned(Group::Multi, false), multi(r))
            }),
            count("Table VI: learned successes", &|r| {
                r.successes(&[Group::Multi], true)
            }),
            count("Table VI: image successes", &|r| {
                r.successes(&[Group::Multi], false)
            }),
            count("all trials: learned successes", &|r| {
                (r.all.learned.successes, r.all.learned.trials)
            }),
            count("all trials: image successes", &|r| {
                (r.all.image.successes, r.all.image.trials)
            }),
            FigureSpread::of(
                "all trials: learned minus image, pp",
                rows.iter()
                    .map(|r| 100.0 * r.all.difference.value)
                    .collect(),
                0,
            ),
            FigureSpread::of(
                "Table II: learned / joint path length",
                rows.iter().map(|r| r.table2_learned_over_joint).collect(),
                0,
            ),
        ];
        Self {
            seeds,
            rows,
            figures,
        }
    }
}

/// A figure's value as the report writes it: a count as it is, a ratio
/// to 3 places, points to 1.
fn value(f: &FigureSpread, v: f64) -> String {
    if f.of > 0 {
        format!("{v:.0}")
    } else if f.figure.ends_with("pp") {
        format!("{v:+.1}")
    } else {
        format!("{v:.3}")
    }
}

/// The spread as Markdown: a row a figure, a column a training.
pub fn report(s: &Spread) -> String {
    let mut out = String::from("# The spread over trainings\n\n");
    out.push_str(&format!(
        "The same study (seeds {}) with the learned distance trained once a training seed, everything else the same: the dataset, the trials, the runs' noise. Neither the joint-space nor the image roadmap depends on the model, so their rows stay the same: a check that only the training changed. A count is of the trials in the column `of`.\n\n",
        s.seeds
            .iter()
            .map(u64::to_string)
            .collect::<Vec<_>>()
            .join(", ")
    ));
    out.push_str("| figure | of |");
    for r in &s.rows {
        out.push_str(&format!(" seed {} |", r.training_seed));
    }
    out.push_str(" min | max | mean | sd |\n|---|---|");
    out.push_str(&"---|".repeat(s.rows.len() + 4));
    out.push('\n');
    for f in &s.figures {
        out.push_str(&format!(
            "| {} | {} |",
            f.figure,
            if f.of > 0 {
                f.of.to_string()
            } else {
                String::new()
            }
        ));
        for v in &f.values {
            out.push_str(&format!(" {} |", value(f, *v)));
        }
        out.push_str(&format!(
            " {} | {} | {} | {:.2} |\n",
            value(f, f.min),
            value(f, f.max),
            if f.of > 0 {
                format!("{:.1}", f.mean)
            } else {
                value(f, f.mean)
            },
            f.sd
        ));
    }
    out.push_str("\n| training seed | model checksum | best validation loss | study, s |\n|---|---|---|---|\n");
    for r in &s.rows {
        out.push_str(&format!(
            "| {} | `{}` | {:.5} | {:.1} |\n",
            r.training_seed, r.model_checksum, r.best_val_loss, r.secs
        ));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(seed: u64, learned: (usize, usize), image: (usize, usize), ratio: f64) -> SpreadRow {
        let comparison = |l: (usize, usize), i: (usize, usize)| {
            Comparison::of(Rate::wilson(l.0, l.1), Rate::wilson(i.0, i.1), (l.1, i.1))
        };
        let groups = vec![
            GroupComparison {
                group: Group::ObstacleFree,
                rates: comparison(learned, image),
            },
            GroupComparison {
                group: Group::Multi,
                rates: Comparison::of(Rate::wilson(3, 4), Rate::wilson(2, 4), (4, 2)),
            },
        ];
        SpreadRow {
            training_seed: seed,
            model_checksum: format!("{seed:016x}"),
            best_val_loss: 0.01,
            all: comparison((learned.0 + 3, learned.1 + 4), (image.0 + 2, image.1 + 4)),
            groups,
            joint_tables_4_5: Rate::wilson(9, 10),
            table2_learned_over_joint: ratio,
            secs: 1.0,
        }
    }

    /// Each figure takes its value from each row, in order, with the
    /// sample deviation; a single row has no spread.
    #[test]
    fn figures_are_each_rows_value_with_their_range_and_deviation() {
        let s = Spread::new(
            vec![7],
            vec![
                row(42, (9, 10), (8, 10), 1.1),
                row(43, (7, 10), (8, 10), 1.2),
            ],
        );
        let fig = |name: &str| s.figures.iter().find(|f| f.figure == name).expect(name);
        let learned = fig("Tables IV-V: learned successes");
        assert_eq!(learned.values, vec![9.0, 7.0]);
        assert_eq!((learned.min, learned.max, learned.of), (7.0, 9.0, 10));
        assert!((learned.mean - 8.0).abs() < 1e-12);
        assert!((learned.sd - 2f64.sqrt()).abs() < 1e-12);
        assert_eq!(fig("Table VI: learned planned").values, vec![4.0, 4.0]);
        assert_eq!(fig("Table VI: image planned").values, vec![2.0, 2.0]);
        assert_eq!(fig("Table VI: image planned").of, 4);
        assert_eq!(
            fig("Tables IV-V: joint-space successes").values,
            vec![9.0, 9.0]
        );
        let pp = fig("all trials: learned minus image, pp");
        assert!((pp.values[0] - 100.0 * (12.0 / 14.0 - 10.0 / 14.0)).abs() < 1e-9);
        let report = report(&s);
        assert!(
            report.contains("| Tables IV-V: learned successes | 10 | 9 | 7 | 7 | 9 | 8.0 | 1.41 |"),
            "{report}"
        );
        assert!(
            report.contains("| Table II: learned / joint path length |  | 1.100 | 1.200 |"),
            "{report}"
        );
        let one = Spread::new(vec![7], vec![row(42, (9, 10), (8, 10), 1.1)]);
        assert!(one.figures.iter().all(|f| f.sd == 0.0 && f.min == f.max));
    }
}
