//! The ablation: the study run from the paper's conditions to ours, one
//! change at a time ([`steps`]), each run's learned and image success per
//! group with the difference and its interval for paired outcomes
//! ([`compare`], [`paired_difference`]), the report
//! ([`report`]) and its chart ([`crate::charts::ablation`]).
//!
//! The paper's conditions, as near as the simulator allows
//! ([`authors`]): the keypoint chain of zero width with the scenes' own
//! margins, no table drawn in the scenes, no joint envelope, raw
//! keypoints (no tracker), Jacobian samples of one control period, no
//! camera-delay compensation, the learned roadmap its learned k-nearest
//! alone. Each later step adds one of ours, in the order they were added
//! to the project, until the study's defaults; then the defaults and the
//! paper's conditions again on the `limits` and `ideal` simulator
//! profiles.

use std::collections::BTreeMap;

use serde::Serialize;

use crate::error::Result;
use crate::paper::{BodyWidth, Group, Inputs, Method, Progress, Study, StudyConfig};
use crate::stats::Rate;
use kspace_sim::panda::SimProfile;

/// One configuration of the ablation.
#[derive(Debug, Clone)]
pub struct Step {
    /// A short name ("authors", "+ tracker", ...).
    pub name: String,
    /// What it changes from the step before.
    pub change: String,
    /// The study's settings.
    pub config: StudyConfig,
}

/// The paper's conditions on the simulator, from the study's settings
/// `ours` (seeds, trial counts, servo values and profile kept).
pub fn authors(ours: &StudyConfig) -> StudyConfig {
    let mut cfg = ours.clone();
    cfg.body = BodyWidth::Thin;
    cfg.margin_px = None;
    cfg.table_in_scenes = false;
    cfg.envelope_slack_rad = None;
    cfg.tracked = false;
    cfg.servo.jacobian_stride = 1;
    cfg.servo.camera_delay_secs = Some(0.0);
    cfg.learned_image_neighbours = Some(0);
    cfg.multi_starts = crate::paper::MultiStarts::BetweenObstacles;
    cfg
}

/// Which conditions a study's settings are.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum Protocol {
    /// The paper's conditions as near as the simulator allows ([`authors`]).
    Authors,
    /// The study's defaults.
    Ours,
    /// Neither: some of one and some of the other (an ablation's middle
    /// steps, or options given one by one).
    Mixed,
}

impl Protocol {
    /// The protocol of `cfg`, judged on the settings the two differ in
    /// (the seeds, trial counts and simulator profile aside).
    pub fn of(cfg: &StudyConfig) -> Self {
        let ours = StudyConfig::default();
        let key = |c: &StudyConfig| {
            format!(
                "{:?} {:?} {} {:?} {} {} {:?} {:?} {:?}",
                c.body,
                c.margin_px,
                c.table_in_scenes,
                c.envelope_slack_rad,
                c.tracked,
                c.servo.jacobian_stride,
                c.servo.camera_delay_secs,
                c.learned_image_neighbours,
                c.multi_starts
            )
        };
        let k = key(cfg);
        if k == key(&authors(&ours)) {
            Self::Authors
        } else if k == key(&ours) {
            Self::Ours
        } else {
            Self::Mixed
        }
    }
}

impl std::fmt::Display for Protocol {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Self::Authors => "authors",
            Self::Ours => "ours",
            Self::Mixed => "mixed",
        })
    }
}

/// One step's change: takes `ours`'s setting into the config.
type Apply = fn(&mut StudyConfig, &StudyConfig);

/// From [`authors`] to `ours`, one change at a time, then `ours` and
/// [`authors`] on the `limits` and `ideal` profiles.
pub fn steps(ours: &StudyConfig) -> Vec<Step> {
    let mut cfg = authors(ours);
    let mut out = vec![Step {
        name: "authors".into(),
        change: "the paper's conditions: a chain of zero width with the scenes' margins, no table drawn, no envelope, raw keypoints, Jacobian samples of one period, no delay compensation, the learned k-nearest alone, Table VI's starts between the obstacles".into(),
        config: cfg.clone(),
    }];
    let changes: [(&str, &str, Apply); 8] = [
        (
            "+ any start",
            "Table VI's trials start anywhere free, not between the obstacles",
            |c, o| {
                c.multi_starts = o.multi_starts;
            },
        ),
        (
            "+ tracker",
            "keypoints through the tracker (strays rejected, misses filled)",
            |c, o| {
                c.tracked = o.tracked;
            },
        ),
        (
            "+ stride",
            "each Jacobian sample spans 3 control periods",
            |c, o| {
                c.servo.jacobian_stride = o.servo.jacobian_stride;
            },
        ),
        (
            "+ delay",
            "the camera's delay estimated and compensated",
            |c, o| {
                c.servo.camera_delay_secs = o.servo.camera_delay_secs;
            },
        ),
        (
            "+ width",
            "the arm's measured width, obstacles grown 10 px beyond it",
            |c, o| {
                c.body = o.body.clone();
                c.margin_px = o.margin_px;
            },
        ),
        ("+ table", "the table drawn in every scene", |c, o| {
            c.table_in_scenes = o.table_in_scenes;
        }),
        (
            "+ envelope",
            "the joints kept within the collection's range",
            |c, o| {
                c.envelope_slack_rad = o.envelope_slack_rad;
            },
        ),
        (
            "+ image edges",
            "the learned roadmap joined to its image-space neighbours (ours, the study's defaults)",
            |c, o| {
                c.learned_image_neighbours = o.learned_image_neighbours;
            },
        ),
    ];
    for (name, change, apply) in changes {
        apply(&mut cfg, ours);
        out.push(Step {
            name: name.into(),
            change: change.into(),
            config: cfg.clone(),
        });
    }
    let bases = [
        ("", "ours", ours.clone()),
        ("authors, ", "the paper's conditions", authors(ours)),
    ];
    for (prefix, what, base) in bases {
        for profile in [SimProfile::Limits, SimProfile::Ideal] {
            out.push(Step {
                name: format!("{prefix}{profile}"),
                change: format!("{what} on the `{profile}` simulator profile"),
                config: StudyConfig {
                    profile,
                    ..base.clone()
                },
            });
        }
    }
    out
}

/// A difference of two rates with its 95 % interval.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, schemars::JsonSchema)]
pub struct Difference {
    /// `a - b`.
    pub value: f64,
    /// The interval's lower end.
    pub low: f64,
    /// Its upper end.
    pub high: f64,
}

/// The difference of two rates, `a - b`, with Newcombe's hybrid score
/// interval (his method 10: from the two Wilson intervals). It treats the
/// two as independent; the study's roadmaps share their trials, whose
/// outcomes go together, so for them it is wider than a paired interval
/// would typically be.
pub fn difference(a: Rate, b: Rate) -> Difference {
    let value = a.rate - b.rate;
    Difference {
        value,
        low: value - ((a.rate - a.low).powi(2) + (b.high - b.rate).powi(2)).sqrt(),
        high: value + ((a.high - a.rate).powi(2) + (b.rate - b.low).powi(2)).sqrt(),
    }
}

/// The two roadmaps' outcomes on the same trials, trial by trial.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, schemars::JsonSchema)]
pub struct Paired {
    /// Trials both succeeded in.
    pub both: usize,
    /// Trials only the learned roadmap succeeded in.
    pub learned_only: usize,
    /// Trials only the image roadmap succeeded in.
    pub image_only: usize,
    /// Trials neither succeeded in.
    pub neither: usize,
}

impl Paired {
    /// The trials.
    pub fn trials(&self) -> usize {
        self.both + self.learned_only + self.image_only + self.neither
    }
}

/// The difference of two rates measured on the same trials, learned minus
/// image, with Newcombe's interval for paired data (his 1998 paper on
/// paired proportions, method 10: the two Wilson intervals squared and
/// added less twice their correlation, the phi coefficient of the 2x2
/// table with his continuity correction, as Altman et al.'s *Statistics
/// with Confidence* works it). Where the outcomes go together it is
/// narrower than [`difference`]; with phi 0 the two are the same. `None`
/// for no trials.
pub fn paired_difference(p: Paired) -> Option<Difference> {
    let n = p.trials();
    if n == 0 {
        return None;
    }
    let (l, i) = (p.both + p.learned_only, p.both + p.image_only);
    let (r1, r2) = (Rate::wilson(l, n), Rate::wilson(i, n));
    let margins = [l, n - l, i, n - i].map(|m| m as f64);
    let a_d_less_b_c =
        p.both as f64 * p.neither as f64 - p.learned_only as f64 * p.image_only as f64;
    let half = n as f64 / 2.0;
    let corrected = if a_d_less_b_c > half {
        a_d_less_b_c - half
    } else if a_d_less_b_c < 0.0 {
        a_d_less_b_c
    } else {
        0.0
    };
    let denominator = margins.iter().product::<f64>().sqrt();
    let phi = if denominator > 0.0 {
        corrected / denominator
    } else {
        0.0
    };
    let value = r1.rate - r2.rate;
    let (dl1, du1) = (r1.rate - r1.low, r1.high - r1.rate);
    let (dl2, du2) = (r2.rate - r2.low, r2.high - r2.rate);
    let spread = |x: f64, y: f64| (x * x - 2.0 * phi * x * y + y * y).max(0.0).sqrt();
    Some(Difference {
        value,
        low: (value - spread(dl1, du2)).max(-1.0),
        high: (value + spread(dl2, du1)).min(1.0),
    })
}

/// The learned and image roadmaps' successes over some trials.
#[derive(Debug, Clone, Serialize, schemars::JsonSchema)]
pub struct Comparison {
    /// The learned roadmap's successes.
    pub learned: Rate,
    /// The image roadmap's.
    pub image: Rate,
    /// Learned minus image, with the interval for independent samples
    /// ([`difference`]).
    pub difference: Difference,
    /// The outcomes trial by trial, where the two ran the same trials.
    pub paired: Option<Paired>,
    /// Learned minus image with the interval for paired outcomes
    /// ([`paired_difference`]), where they are known.
    pub paired_difference: Option<Difference>,
    /// The trials the learned roadmap found a path for.
    pub learned_planned: usize,
    /// The trials the image roadmap found a path for.
    pub image_planned: usize,
}

impl Comparison {
    /// The two rates and their difference, with the trials each planned.
    pub fn of(learned: Rate, image: Rate, planned: (usize, usize)) -> Self {
        Self {
            learned,
            image,
            difference: difference(learned, image),
            paired: None,
            paired_difference: None,
            learned_planned: planned.0,
            image_planned: planned.1,
        }
    }

    /// With the outcomes trial by trial, and so the paired interval.
    pub fn with_pairs(self, pairs: Paired) -> Self {
        Self {
            paired: Some(pairs),
            paired_difference: paired_difference(pairs),
            ..self
        }
    }

    /// The difference the report shows: the paired one where the
    /// outcomes are paired, else the one for independent samples.
    pub fn shown_difference(&self) -> &Difference {
        self.paired_difference.as_ref().unwrap_or(&self.difference)
    }
}

/// The learned and image roadmaps' outcomes of `study`'s trials in the
/// groups `which`, paired trial by trial (the same seed, scene, start and
/// goal, in order).
fn pairs_of(study: &Study, which: &[Group]) -> Paired {
    type Key<'a> = (u64, &'a str, usize, usize);
    fn key(t: &crate::paper::TrialRecord) -> Key<'_> {
        (t.seed, t.scene.as_str(), t.start, t.goal)
    }
    let mut learned: BTreeMap<Key<'_>, std::collections::VecDeque<bool>> = BTreeMap::new();
    let in_groups = |t: &&crate::paper::TrialRecord| which.contains(&t.group);
    for t in study.trials.iter().filter(in_groups) {
        if t.method == Method::Learned {
            learned.entry(key(t)).or_default().push_back(t.success);
        }
    }
    let mut p = Paired::default();
    for t in study.trials.iter().filter(in_groups) {
        if t.method != Method::Image {
            continue;
        }
        let Some(l) = learned
            .get_mut(&key(t))
            .and_then(std::collections::VecDeque::pop_front)
        else {
            continue;
        };
        match (l, t.success) {
            (true, true) => p.both += 1,
            (true, false) => p.learned_only += 1,
            (false, true) => p.image_only += 1,
            (false, false) => p.neither += 1,
        }
    }
    p
}

/// One group's comparison.
#[derive(Debug, Clone, Serialize, schemars::JsonSchema)]
pub struct GroupComparison {
    /// The group.
    pub group: Group,
    /// Its trials' successes.
    #[serde(flatten)]
    pub rates: Comparison,
}

/// The learned and image roadmaps' successes in each group of `study`,
/// and over all its trials.
pub fn compare(study: &Study) -> (Vec<GroupComparison>, Comparison) {
    // A method's successes and the trials it planned, in one group.
    let of = |group: Group, method: Method| {
        study
            .cell(group, method)
            .map_or((Rate::wilson(0, 0), 0), |c| {
                (c.control, c.planning.successes)
            })
    };
    let groups: Vec<GroupComparison> = Group::ALL
        .into_iter()
        .map(|group| {
            let (learned, image) = (of(group, Method::Learned), of(group, Method::Image));
            GroupComparison {
                group,
                rates: Comparison::of(learned.0, image.0, (learned.1, image.1))
                    .with_pairs(pairs_of(study, &[group])),
            }
        })
        .collect();
    let pooled = |pick: fn(&Comparison) -> Rate| {
        let (s, t) = groups
            .iter()
            .map(|g| pick(&g.rates))
            .fold((0, 0), |(s, t), r| (s + r.successes, t + r.trials));
        Rate::wilson(s, t)
    };
    let all = Comparison::of(
        pooled(|c| c.learned),
        pooled(|c| c.image),
        (
            groups.iter().map(|g| g.rates.learned_planned).sum(),
            groups.iter().map(|g| g.rates.image_planned).sum(),
        ),
    )
    .with_pairs(pairs_of(study, &Group::ALL));
    (groups, all)
}

/// One step's results.
#[derive(Debug, Clone, Serialize, schemars::JsonSchema)]
pub struct AblationRow {
    /// The step's name.
    pub name: String,
    /// What it changed.
    pub change: String,
    /// The simulator profile.
    pub sim_profile: String,
    /// Per group.
    pub groups: Vec<GroupComparison>,
    /// Over all the groups' trials.
    pub all: Comparison,
    /// Its study's wall time, seconds.
    pub secs: f64,
}

/// The ablation's results: `ablation.json`.
#[derive(Debug, Clone, Serialize, schemars::JsonSchema)]
pub struct Ablation {
    /// The seeds every step ran.
    pub seeds: Vec<u64>,
    /// The steps, in order.
    pub rows: Vec<AblationRow>,
}

/// Runs the study once a step.
///
/// # Errors
/// The study's.
pub fn run(steps: &[Step], inputs: &Inputs, progress: &dyn Progress) -> Result<Ablation> {
    let mut rows = Vec::with_capacity(steps.len());
    for step in steps {
        tracing::info!(step = %step.name, "ablation step");
        let study = crate::paper::run(&step.config, inputs, progress)?;
        let (groups, all) = compare(&study);
        rows.push(AblationRow {
            name: step.name.clone(),
            change: step.change.clone(),
            sim_profile: step.config.profile.to_string(),
            groups,
            all,
            secs: study.meta.secs,
        });
    }
    Ok(Ablation {
        seeds: steps
            .first()
            .map_or_else(Vec::new, |s| s.config.seeds.clone()),
        rows,
    })
}

/// The group as the ablation's report names it.
pub(crate) fn group_name(g: Group) -> &'static str {
    match g {
        Group::ObstacleFree => "obstacle-free",
        Group::Obstacles => "one obstacle",
        Group::Multi => "multi-obstacle",
        Group::Shelf => "shelf",
    }
}

/// Whether the interval lies above zero at the precision the report
/// shows (0.1 percentage points).
fn above_zero(d: &Difference) -> bool {
    d.low >= 0.0005
}

/// Whether it lies below zero at that precision.
fn below_zero(d: &Difference) -> bool {
    d.high <= -0.0005
}

/// "+3.1 pp (-1.0 to +7.2)".
fn describe(d: &Difference) -> String {
    format!(
        "{:+.1} pp ({:+.1} to {:+.1})",
        100.0 * d.value,
        100.0 * d.low,
        100.0 * d.high
    )
}

/// The ablation as Markdown: a table a group, and what the intervals say.
pub fn report(ab: &Ablation) -> String {
    let mut out = String::from("# The ablation: from the paper's conditions to ours\n\n");
    out.push_str(&format!(
        "Seeds {}; each row is the whole study under that row's settings, each adding one change to the row above up to ours; then ours and the authors' conditions on the other simulator profiles. Success of the learned and image roadmaps with 95 % Wilson intervals; the difference (learned minus image, percentage points) with Newcombe's interval for paired outcomes (the two roadmaps run the same trials; `ablation.json` also keeps the interval for independent samples, `difference`). Chart: `ablation.png`.\n\n",
        ab.seeds
            .iter()
            .map(u64::to_string)
            .collect::<Vec<_>>()
            .join(", ")
    ));
    out.push_str("| step | change | profile | all: learned | all: image | all: difference | planned, learned / image |\n|---|---|---|---|---|---|---|\n");
    for r in &ab.rows {
        out.push_str(&format!(
            "| {} | {} | {} | {} | {} | {} | {} / {} |\n",
            r.name,
            r.change,
            r.sim_profile,
            r.all.learned.describe(),
            r.all.image.describe(),
            describe(r.all.shown_difference()),
            r.all.learned_planned,
            r.all.image_planned
        ));
    }
    let mut by_group: BTreeMap<Group, Vec<(&AblationRow, &Comparison)>> = BTreeMap::new();
    for r in &ab.rows {
        for g in &r.groups {
            by_group.entry(g.group).or_default().push((r, &g.rates));
        }
    }
    for (group, rows) in by_group {
        out.push_str(&format!(
            "\n## {}\n\n| step | learned | image | difference | planned, learned / image |\n|---|---|---|---|---|\n",
            group_name(group)
        ));
        for (r, g) in rows {
            out.push_str(&format!(
                "| {} | {} | {} | {} | {} / {} |\n",
                r.name,
                g.learned.describe(),
                g.image.describe(),
                describe(g.shown_difference()),
                g.learned_planned,
                g.image_planned
            ));
        }
    }
    out.push_str("\n## What the intervals say\n\n");
    let mut favoured: Vec<String> = Vec::new();
    for r in &ab.rows {
        if above_zero(r.all.shown_difference()) {
            favoured.push(format!("{} (all trials)", r.name));
        }
        for g in r
            .groups
            .iter()
            .filter(|g| above_zero(g.rates.shown_difference()))
        {
            favoured.push(format!("{} ({})", r.name, group_name(g.group)));
        }
    }
    if favoured.is_empty() {
        out.push_str("In no row and no group does the interval of the difference lie above zero: under none of these conditions does the study show the learned roadmap succeeding more often than the image roadmap with 95 % confidence.\n");
    } else {
        out.push_str(&format!(
            "The interval of the difference lies above zero (the learned roadmap succeeds more often with 95 % confidence) in: {}.\n",
            favoured.join("; ")
        ));
    }
    let against: Vec<String> = ab
        .rows
        .iter()
        .flat_map(|r| {
            r.groups
                .iter()
                .filter(|g| below_zero(g.rates.shown_difference()))
                .map(move |g| format!("{} ({})", r.name, group_name(g.group)))
        })
        .collect();
    if !against.is_empty() {
        out.push_str(&format!(
            "It lies below zero (the image roadmap succeeds more often) in: {}.\n",
            against.join("; ")
        ));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_difference_interval_matches_newcombes_example() {
        // Newcombe (1998), Table II, example (a): 56/70 against 48/80,
        // method 10: 0.0524 to 0.3339.
        let d = difference(Rate::wilson(56, 70), Rate::wilson(48, 80));
        assert!((d.value - 0.2).abs() < 1e-12);
        assert!((d.low - 0.0524).abs() < 5e-4, "{}", d.low);
        assert!((d.high - 0.3339).abs() < 5e-4, "{}", d.high);
    }

    /// With phi 0 the paired interval is the independent one; where the
    /// outcomes go together it is narrower; swapping the roadmaps negates
    /// it; agreement on every trial gives 0 inside a narrow interval.
    #[test]
    fn the_paired_interval_narrows_with_agreement_and_is_antisymmetric() {
        let p = |both, learned_only, image_only, neither| Paired {
            both,
            learned_only,
            image_only,
            neither,
        };
        let independent = |q: Paired| {
            let n = q.trials();
            difference(
                Rate::wilson(q.both + q.learned_only, n),
                Rate::wilson(q.both + q.image_only, n),
            )
        };
        // ad - bc = 25 - 25 = 0: phi 0.
        let zero_phi = p(5, 5, 5, 5);
        let (a, b) = (
            paired_difference(zero_phi).expect("trials"),
            independent(zero_phi),
        );
        assert!((a.low - b.low).abs() < 1e-12 && (a.high - b.high).abs() < 1e-12);
        // Mostly agreeing: 280 both, 10 learned only, 4 image only, 16 neither.
        let agree = p(280, 10, 4, 16);
        let (a, b) = (
            paired_difference(agree).expect("trials"),
            independent(agree),
        );
        assert!((a.value - 6.0 / 310.0).abs() < 1e-12);
        assert!(a.low > b.low && a.high < b.high, "{a:?} not inside {b:?}");
        assert!(a.low <= a.value && a.value <= a.high);
        let swapped = paired_difference(p(280, 4, 10, 16)).expect("trials");
        assert!((swapped.low + a.high).abs() < 1e-12 && (swapped.high + a.low).abs() < 1e-12);
        let same = paired_difference(p(290, 0, 0, 20)).expect("trials");
        assert_eq!(same.value, 0.0);
        assert!(same.low < 0.0 && same.high > 0.0);
        assert!(
            same.high - same.low
                < independent(p(290, 0, 0, 20)).high - independent(p(290, 0, 0, 20)).low
        );
        assert!(paired_difference(Paired::default()).is_none());
        // Everything one way stays within [-1, 1].
        let all = paired_difference(p(0, 7, 0, 0)).expect("trials");
        assert!(all.high <= 1.0 && all.low >= -1.0 && all.value == 1.0);
    }

    /// A group with its learned and image (successes, trials).
    type Counts = (Group, (usize, usize), (usize, usize));

    fn row(name: &str, groups: &[Counts]) -> AblationRow {
        let groups: Vec<GroupComparison> = groups
            .iter()
            .map(|&(group, l, i)| GroupComparison {
                group,
                rates: Comparison::of(Rate::wilson(l.0, l.1), Rate::wilson(i.0, i.1), (l.1, i.1)),
            })
            .collect();
        let (l, i) = groups.iter().fold(((0, 0), (0, 0)), |(l, i), g| {
            (
                (
                    l.0 + g.rates.learned.successes,
                    l.1 + g.rates.learned.trials,
                ),
                (i.0 + g.rates.image.successes, i.1 + g.rates.image.trials),
            )
        });
        AblationRow {
            name: name.into(),
            change: "a change".into(),
            sim_profile: "paper".into(),
            all: Comparison::of(Rate::wilson(l.0, l.1), Rate::wilson(i.0, i.1), (l.1, i.1)),
            groups,
            secs: 1.0,
        }
    }

    #[test]
    fn the_report_says_where_the_difference_is_sure_and_where_it_is_not() {
        let even = row(
            "even",
            &[
                (Group::ObstacleFree, (50, 60), (48, 60)),
                (Group::Multi, (5, 10), (6, 10)),
            ],
        );
        let ab = Ablation {
            seeds: vec![7, 8],
            rows: vec![even.clone()],
        };
        let text = report(&ab);
        assert!(text.contains("In no row and no group"), "{text}");
        assert!(
            text.contains("| even | 50/60 (83 %, 72-91 %) | 48/60"),
            "{text}"
        );
        let apart = row(
            "apart",
            &[
                (Group::ObstacleFree, (58, 60), (30, 60)),
                (Group::Multi, (1, 10), (9, 10)),
            ],
        );
        let text = report(&Ablation {
            seeds: vec![7],
            rows: vec![even, apart],
        });
        assert!(text.contains("lies above zero (the learned roadmap succeeds more often with 95 % confidence) in: apart (all trials); apart (obstacle-free)."), "{text}");
        assert!(
            text.contains(
                "below zero (the image roadmap succeeds more often) in: apart (multi-obstacle)."
            ),
            "{text}"
        );
        let chart = crate::charts::ablation(
            &Ablation {
                seeds: vec![7],
                rows: vec![row("a", &[(Group::Shelf, (1, 2), (2, 2))])],
            },
            320,
            200,
        )
        .expect("draws");
        assert!(chart.rgb.iter().any(|&v| v < 128));
        assert!(
            crate::charts::ablation(
                &Ablation {
                    seeds: vec![],
                    rows: vec![]
                },
                320,
                200
            )
            .is_err()
        );
    }

    #[test]
    fn the_steps_go_from_the_authors_conditions_to_ours_one_change_at_a_time() {
        let ours = StudyConfig::default();
        let steps = steps(&ours);
        assert_eq!(steps.len(), 13);
        let first = &steps[0].config;
        assert_eq!(first.body, BodyWidth::Thin);
        assert!(!first.tracked && !first.table_in_scenes);
        assert_eq!(first.learned_image_neighbours, Some(0));
        assert_eq!(first.servo.jacobian_stride, 1);
        assert_eq!(
            first.multi_starts,
            crate::paper::MultiStarts::BetweenObstacles
        );
        // The last of the chain is ours, whatever the order of the changes.
        let last = &steps[8].config;
        assert_eq!(format!("{last:?}"), format!("{ours:?}"));
        // Each step differs from the one before in one respect.
        let fingerprint = |c: &StudyConfig| {
            [
                c.tracked.to_string(),
                c.servo.jacobian_stride.to_string(),
                format!("{:?}", c.servo.camera_delay_secs),
                format!("{:?}{:?}", c.body, c.margin_px),
                c.table_in_scenes.to_string(),
                format!("{:?}", c.envelope_slack_rad),
                format!("{:?}", c.learned_image_neighbours),
                format!("{:?}", c.multi_starts),
            ]
        };
        for w in steps[..9].windows(2) {
            let (a, b) = (fingerprint(&w[0].config), fingerprint(&w[1].config));
            let changed = a.iter().zip(&b).filter(|(x, y)| x != y).count();
            assert_eq!(changed, 1, "{} -> {}", w[0].name, w[1].name);
        }
        assert_eq!(Protocol::of(first), Protocol::Authors);
        assert_eq!(Protocol::of(last), Protocol::Ours);
        assert!(
            steps[1..8]
                .iter()
                .all(|s| Protocol::of(&s.config) == Protocol::Mixed)
        );
        assert_eq!(steps[9].config.profile, SimProfile::Limits);
        assert_eq!(steps[10].config.profile, SimProfile::Ideal);
        for (s, profile) in steps[11..]
            .iter()
            .zip([SimProfile::Limits, SimProfile::Ideal])
        {
            assert_eq!(s.config.profile, profile);
            assert_eq!(Protocol::of(&s.config), Protocol::Authors);
        }
    }
}
