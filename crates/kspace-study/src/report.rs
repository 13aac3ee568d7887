//! The Markdown report of a [`Study`]: each table beside the paper's
//! figures, which are data ([`Reference`], `data/paper-reference.json`).

use std::collections::BTreeMap;
use std::fmt::Write as _;

use serde::Deserialize;

use crate::paper::{Cell, Group, Method, MetricKind, Study};
use crate::stats::Rate;

/// The paper's figures (its real-Panda study), read from
/// `data/paper-reference.json`.
#[derive(Debug, Clone, Deserialize)]
pub struct Reference {
    /// Where they come from.
    pub source: String,
    /// Table I.
    pub table1: RefTable1,
    /// Table II, rad.
    pub table2_mean_joint_distance_rad: BTreeMap<String, f64>,
    /// Table III: group -> roadmap -> measure -> value.
    pub table3: BTreeMap<String, BTreeMap<String, BTreeMap<String, f64>>>,
    /// Tables IV-V: group -> roadmap -> measure -> value.
    pub table4_5: BTreeMap<String, BTreeMap<String, BTreeMap<String, f64>>>,
    /// Table V: "image_succeeded" or "image_failed" -> roadmap -> measure
    /// (Table III's, and "trials") -> value.
    pub table5: BTreeMap<String, BTreeMap<String, BTreeMap<String, f64>>>,
    /// Table VI: method -> "planning"/"control" -> [successes, trials].
    pub table6: BTreeMap<String, BTreeMap<String, [u32; 2]>>,
    /// Table VII, as Table VI.
    pub table7: BTreeMap<String, BTreeMap<String, [u32; 2]>>,
}

/// Table I of the paper.
#[derive(Debug, Clone, Deserialize)]
pub struct RefTable1 {
    /// Build seconds by roadmap.
    pub build_secs: BTreeMap<String, f64>,
    /// Query seconds by roadmap.
    pub mean_query_secs: BTreeMap<String, f64>,
}

impl Reference {
    /// The paper's figures, built into the crate.
    ///
    /// # Panics
    /// Never for the shipped file (a test parses it).
    pub fn paper() -> Self {
        serde_json::from_str(include_str!("../data/paper-reference.json"))
            .expect("the shipped paper reference parses")
    }

    fn t3(&self, group: Group, kind: MetricKind, key: &str) -> Option<f64> {
        self.table3
            .get(group_key(group))?
            .get(kind.name())?
            .get(key)
            .copied()
    }

    fn t5(&self, part: &str, kind: MetricKind, key: &str) -> Option<f64> {
        self.table5.get(part)?.get(kind.name())?.get(key).copied()
    }

    fn t45(&self, group: Group, kind: MetricKind, key: &str) -> Option<f64> {
        self.table4_5
            .get(group_key(group))?
            .get(kind.name())?
            .get(key)
            .copied()
    }

    fn frac(table: &BTreeMap<String, BTreeMap<String, [u32; 2]>>, m: Method, key: &str) -> String {
        table
            .get(m.name())
            .and_then(|t| t.get(key))
            .map_or_else(|| "-".into(), |[s, n]| format!("{s}/{n}"))
    }
}

fn group_key(g: Group) -> &'static str {
    match g {
        Group::ObstacleFree => "obstacle_free",
        Group::Obstacles => "obstacles",
        Group::Multi => "multi",
        Group::Shelf => "shelf",
    }
}

fn num(x: f64, digits: usize) -> String {
    if x.is_finite() {
        format!("{x:.digits$}")
    } else {
        "n/a".into()
    }
}

fn with_ref(x: f64, digits: usize, r: Option<f64>) -> String {
    match r {
        Some(r) => format!("{} ({r})", num(x, digits)),
        None => num(x, digits),
    }
}

fn label(m: Method) -> &'static str {
    match m {
        Method::Joint => "Joint space",
        Method::Learned => "Learned",
        Method::Image => "Image space",
        Method::Apf => "APF",
    }
}

fn mm(x: Option<f64>) -> String {
    x.map_or_else(|| "n/a".into(), |m| format!("{:.0}", 1000.0 * m))
}

fn failures(c: &Cell) -> String {
    if c.failures.is_empty() {
        return "none".into();
    }
    c.failures
        .iter()
        .map(|(k, n)| format!("{k} ({n})"))
        .collect::<Vec<_>>()
        .join("; ")
}

/// The report for `study`: its set-up, then each of the paper's tables
/// beside the paper's figures, the vision runs, the trials not drawn and
/// Fig. 5.
pub fn markdown(study: &Study) -> String {
    let r = Reference::paper();
    let mut out = String::new();
    header(&mut out, study);
    table1(&mut out, study, &r);
    table2(&mut out, study, &r);
    table3(&mut out, study, &r);
    tables_4_5(&mut out, study, &r);
    table5(&mut out, study, &r);
    if let Some(v) = &study.vision {
        vision(&mut out, study, v);
    }
    tables_6_7(&mut out, study, &r);
    if !study.skipped.is_empty() {
        out.push_str("\n## Trials not drawn\n\nNo start/goal pair met the conditions (not run, not counted):\n\n");
        for k in &study.skipped {
            let _ = writeln!(
                out,
                "- seed {}, {} ({}): {}",
                k.seed,
                k.scene,
                group_key(k.group),
                k.reason
            );
        }
    }
    out.push_str("\n## Fig. 5\n\n`figures/fig5_edge_joint_displacement.png`: the share of roadmap edges by true joint displacement. Scene pictures (first seed): `figures/*.png`.\n");
    out
}

/// The groups of Tables III-V.
const GROUPS_3_5: [Group; 2] = [Group::ObstacleFree, Group::Obstacles];

/// What the study was: seeds, nodes, profile, the arm's width, margins.
fn header(out: &mut String, study: &Study) {
    let m = &study.meta;
    let _ = write!(
        out,
        "# The paper's study on the simulated Panda\n\n\
         {} seeds ({}), {} roadmap nodes, k = {}, simulator profile `{}`, keypoint noise {} px{}, \
         {} simulated runs; dataset {}, model {}; {} s in all. Protocol: {}.\n\n\
         The planner took the arm as {}.\n\n\
         Every run is judged from the simulator's ground truth: the goal reached, joints within \
         their limits, and no contact of the arm's link hulls (franka-description's meshes) with an \
         obstacle's body or the table at any 1 kHz tick, in 3-D. Success rates carry 95 % Wilson \
         intervals; a planning failure fails its trial. Times of motion are **simulated** seconds. \
         Paper figures (real Panda, one run per trial) in parentheses. Definitions: \
         `docs/experiments.md`; every trial: `results.json`.\n\n",
        m.seeds.len(),
        m.seeds
            .iter()
            .map(u64::to_string)
            .collect::<Vec<_>>()
            .join(", "),
        m.nodes,
        m.k,
        m.sim_profile,
        m.noise_px,
        if m.tracked {
            ", tracked"
        } else {
            ", untracked"
        },
        m.runs,
        m.dataset_checksum,
        m.model_checksum,
        num(m.secs, 0),
        match m.protocol {
            crate::ablation::Protocol::Authors => "`authors`, the paper's conditions as near as the simulator allows (`docs/experiments.md`)".to_owned(),
            crate::ablation::Protocol::Ours => "`ours`, the study's defaults".to_owned(),
            crate::ablation::Protocol::Mixed => format!(
                "`mixed` (some of the paper's conditions, some of ours: Jacobian samples of {} period(s), {})",
                m.jacobian_stride,
                match m.camera_delay_secs {
                    None => "the camera's delay estimated and compensated".to_owned(),
                    Some(d) => format!("a camera delay of {d} s taken"),
                }
            ),
        },
        if m.body_radii_px.is_empty() {
            "a chain of zero width (only the scenes' margins keep its links off the obstacles)"
                .to_owned()
        } else {
            format!(
                "capsules around its chain, radii {} px (measured from pictures of the nodes)",
                m.body_radii_px
                    .iter()
                    .map(|r| format!("{r:.0}"))
                    .collect::<Vec<_>>()
                    .join(", ")
            )
        } + &match m.margin_px {
            Some(px) => format!(", every obstacle grown by {px} px beyond that"),
            None => ", every obstacle grown by its scene's margin".to_owned(),
        } + &match m.envelope_slack_rad {
            Some(r) => format!(
                "; the servo kept the joints within {r} rad of the range the collection commanded (dead reckoning from its commands)"
            ),
            None => "; no joint envelope".to_owned(),
        } + if m.table_in_scenes {
            "; every scene also holds the table as drawn in the image (below its edge in the arm's plane, less a notch around the base)"
        } else {
            "; the planner was not told of the table"
        } + &if m.learned_image_neighbours > 0 {
            format!(
                "; the learned roadmap joins each node to its {} nearest in image space as well as its learned k-nearest, every edge weighted by the learned distance",
                m.learned_image_neighbours
            )
        } else {
            "; the learned roadmap is its learned k-nearest alone (the paper's)".to_owned()
        } + match m.multi_starts {
            crate::paper::MultiStarts::Anywhere => "; Table VI's trials start anywhere free",
            crate::paper::MultiStarts::BetweenObstacles => {
                "; Table VI's trials start with the tool between two of the scene's obstacles (as the paper's)"
            }
        }
    );
}

/// Table I: building and querying.
fn table1(out: &mut String, study: &Study, r: &Reference) {
    let t1 = &study.table1;
    out.push_str("## Table I: roadmap creation and average query time (wall s, this machine)\n\n| | Joint space | Learned | Image space |\n|---|---|---|---|\n");
    for (row, ours, paper, digits) in [
        ("Roadmap creation", &t1.build_secs, &r.table1.build_secs, 3),
        (
            "Query path",
            &t1.mean_query_secs,
            &r.table1.mean_query_secs,
            4,
        ),
    ] {
        let _ = write!(out, "| {row} |");
        for k in MetricKind::ALL {
            let _ = write!(
                out,
                " {} |",
                with_ref(
                    ours.get(&k).copied().unwrap_or(f64::NAN),
                    digits,
                    paper.get(k.name()).copied()
                )
            );
        }
        out.push('\n');
    }
    let _ = writeln!(
        out,
        "\nThe learned roadmap's k-nearest search: {}; query times average the lazy queries of every trial.",
        t1.learned_search
    );
    if let Some(e) = &t1.learned_exact {
        let _ = writeln!(
            out,
            "The exact (all-pairs) learned k-nearest took {} s; the fast search's recall@k against it: {}.",
            num(e.knn_secs, 1),
            num(e.fast_recall, 3)
        );
    }
}

/// Table II: obstacle-free paths' joint distance.
fn table2(out: &mut String, study: &Study, r: &Reference) {
    let t2 = &study.table2;
    let _ = write!(
        out,
        "\n## Table II: mean joint distance of obstacle-free paths (rad)\n\n\
         {} random pairs; the means are over the {} pairs that all three roadmaps connected.\n\n\
         | | Joint space | Learned | Image space |\n|---|---|---|---|\n| Mean joint distance |",
        t2.pairs, t2.common_pairs
    );
    for k in MetricKind::ALL {
        let _ = write!(
            out,
            " {} |",
            with_ref(
                t2.mean_joint_distance_rad[&k],
                2,
                r.table2_mean_joint_distance_rad.get(k.name()).copied()
            )
        );
    }
    out.push_str("\n| Pairs connected |");
    for k in MetricKind::ALL {
        let _ = write!(out, " {} |", t2.planned[&k].describe());
    }
    let _ = writeln!(
        out,
        "\n\nLearned / joint space: {} (the paper's {:.2}).",
        num(t2.learned_over_joint, 3),
        r.table2_mean_joint_distance_rad["learned"] / r.table2_mean_joint_distance_rad["joint"]
    );
}

/// Table III: the planned paths.
fn table3(out: &mut String, study: &Study, r: &Reference) {
    let groups = GROUPS_3_5;
    let per = study
        .trials
        .iter()
        .filter(|t| t.group == Group::ObstacleFree)
        .count()
        / 3;
    let per_obst = study
        .trials
        .iter()
        .filter(|t| t.group == Group::Obstacles)
        .count()
        / 3;
    let _ = write!(
        out,
        "\n## Table III: planned paths, {per} obstacle-free and {per_obst} single-obstacle trials\n\n\
         | | Joint (free) | Learned (free) | Image (free) | Joint (obst.) | Learned (obst.) | Image (obst.) |\n|---|---|---|---|---|---|---|\n"
    );
    for (row, key, digits, f) in path_rows() {
        let _ = write!(out, "| {row} |");
        for g in groups {
            for k in MetricKind::ALL {
                let v = study
                    .cell(g, method_of(k))
                    .map_or(f64::NAN, |c| f(&c.paths));
                let _ = write!(out, " {} |", with_ref(v, digits, r.t3(g, k, key)));
            }
        }
        out.push('\n');
    }
}

/// Tables IV-V: control, and the failures by kind.
fn tables_4_5(out: &mut String, study: &Study, r: &Reference) {
    let groups = GROUPS_3_5;
    out.push_str("\n## Tables IV-V: control (adaptive visual servoing)\n\n| | Joint (free) | Learned (free) | Image (free) | Joint (obst.) | Learned (obst.) | Image (obst.) |\n|---|---|---|---|---|---|---|\n");
    let cell_row = |out: &mut String, row: &str, f: &dyn Fn(&Cell, MetricKind, Group) -> String| {
        let _ = write!(out, "| {row} |");
        for g in groups {
            for k in MetricKind::ALL {
                let v = study
                    .cell(g, method_of(k))
                    .map_or_else(|| "n/a".into(), |c| f(c, k, g));
                let _ = write!(out, " {v} |");
            }
        }
        out.push('\n');
    };
    cell_row(out, "Successful runs", &|c, k, g| {
        let paper = match (r.t45(g, k, "successes"), r.t45(g, k, "trials")) {
            (Some(s), Some(n)) => format!(" ({s}/{n})"),
            _ => String::new(),
        };
        format!("{}{paper}", c.control.describe())
    });
    cell_row(out, "Planned", &|c, _, _| frac(&c.planning));
    cell_row(out, "True collisions", &|c, _, _| c.collisions.to_string());
    cell_row(
        out,
        "Least clearance, all runs / median (mm)",
        &|c, _, _| {
            format!(
                "{} / {}",
                mm(c.min_clearance_m),
                mm(c.median_min_clearance_m)
            )
        },
    );
    // The paper's figures are its authors' script's, so those rows hold
    // that script's definitions; ours follow, labelled.
    let rows45: [Row<crate::paper::ControlMeans>; 11] = [
        ("System rise time (s)", "system_rise_secs", 1, |m| {
            m.authors_system_rise_secs
        }),
        ("System settling time (s)", "system_settling_secs", 1, |m| {
            m.authors_system_settling_secs
        }),
        ("End-effector rise time (s)", "ee_rise_secs", 1, |m| {
            m.authors_ee_rise_secs
        }),
        (
            "End-effector settling time (s)",
            "ee_settling_secs",
            1,
            |m| m.authors_ee_settling_secs,
        ),
        ("Overshoot (%)", "overshoot_pct", 2, |m| {
            m.authors_overshoot_pct
        }),
        ("Execution time (s)", "execution_secs", 1, |m| {
            m.execution_secs
        }),
        ("Ours: system rise time (s)", "", 1, |m| m.system_rise_secs),
        ("Ours: system settling time (s)", "", 1, |m| {
            m.system_settling_secs
        }),
        ("Ours: end-effector rise time (s)", "", 1, |m| {
            m.ee_rise_secs
        }),
        ("Ours: end-effector settling time (s)", "", 1, |m| {
            m.ee_settling_secs
        }),
        ("Ours: overshoot (%)", "", 2, |m| m.overshoot_pct),
    ];
    for (row, key, digits, f) in rows45 {
        cell_row(out, &format!("{row}, all runs / successes"), &|c, k, g| {
            let paper = r
                .t45(g, k, key)
                .map_or_else(String::new, |p| format!(" ({p})"));
            format!(
                "{} / {}{paper}",
                num(f(&c.all_runs), digits),
                num(f(&c.successes), digits)
            )
        });
    }
    out.push_str("\nRise, settling and overshoot as the authors' script computes them (each feature keypoint against its own summed initial errors, rise from the run's first sample within 10 % to the final segment's first within 90 %, settling at the final segment's first sample within 4 %; the system figure is the mean over the keypoints), the paper's in brackets; the rows marked *ours* score the remaining path error of all the features together (`docs/experiments.md`). Simulated seconds: the simulated arm moves faster than the paper's real one, so compare the roadmaps with each other, not the seconds with the paper's. Tables VI-VII use the authors' definitions too.\n");
    out.push_str("\nFailures by kind:\n\n");
    for g in groups {
        for k in MetricKind::ALL {
            if let Some(c) = study.cell(g, method_of(k)) {
                let _ = writeln!(
                    out,
                    "- {} ({}): {}",
                    label(c.method),
                    group_key(g).replace('_', "-"),
                    failures(c)
                );
            }
        }
    }
}

/// The first seed's Table IV-V trials through the rendered camera.
fn vision(out: &mut String, study: &Study, v: &crate::paper::VisionResults) {
    let groups = GROUPS_3_5;
    let _ = write!(
        out,
        "\n## Vision: the first seed's Table IV-V trials through the rendered camera\n\n\
             Each run of the learned and image roadmaps again, seeing through the simulator's rendered \
             640x480 camera, the keypoint detector `{}` (confidence >= {}) and the tracker, judged as \
             every run; {} s.\n\n\
             | | Learned (free) | Image (free) | Learned (obst.) | Image (obst.) |\n|---|---|---|---|---|\n",
        v.detector,
        v.min_confidence,
        num(v.secs, 0)
    );
    for (row, exact) in [
        ("Successful runs, exact keypoints", true),
        ("Successful runs, detected keypoints", false),
    ] {
        let _ = write!(out, "| {row} |");
        for g in groups {
            for m in [Method::Learned, Method::Image] {
                let rs: Vec<_> = v
                    .runs
                    .iter()
                    .filter(|x| {
                        study
                            .trials
                            .get(x.trial)
                            .is_some_and(|t| t.group == g && t.method == m)
                    })
                    .collect();
                let ok = rs
                    .iter()
                    .filter(|x| {
                        if exact {
                            x.exact_success
                        } else {
                            x.vision_success
                        }
                    })
                    .count();
                let _ = write!(out, " {} |", Rate::wilson(ok, rs.len()).describe());
            }
        }
        out.push('\n');
    }
    let mut kinds: BTreeMap<&str, usize> = BTreeMap::new();
    for x in v.runs.iter().filter(|x| !x.vision_success) {
        *kinds
            .entry(x.failure_kind.as_deref().unwrap_or("?"))
            .or_default() += 1;
    }
    if !kinds.is_empty() {
        let _ = writeln!(
            out,
            "\nFailures with detected keypoints: {}.",
            kinds
                .iter()
                .map(|(k, n)| format!("{k} ({n})"))
                .collect::<Vec<_>>()
                .join("; ")
        );
    }
}

/// Tables VI and VII: the multi-obstacle scenes and the shelf.
fn tables_6_7(out: &mut String, study: &Study, r: &Reference) {
    for (group, title, table) in [
        (
            Group::Multi,
            "Table VI: the four multi-obstacle scenes",
            &r.table6,
        ),
        (Group::Shelf, "Table VII: the shelf", &r.table7),
    ] {
        let _ = write!(
            out,
            "\n## {title}\n\n| | Planning | Control | True collisions | Least clearance (mm) | System rise (s) | System settling (s) | Overshoot (%) | Execution (s), all / successes |\n|---|---|---|---|---|---|---|---|---|\n"
        );
        for &method in group.methods() {
            let Some(c) = study.cell(group, method) else {
                continue;
            };
            let planning = if method == Method::Apf {
                "n/a".to_owned()
            } else {
                format!(
                    "{} ({})",
                    frac(&c.planning),
                    Reference::frac(table, method, "planning")
                )
            };
            let _ = writeln!(
                out,
                "| {} | {planning} | {} ({}) | {} | {} | {} | {} | {} | {} / {} |",
                label(method),
                c.control.describe(),
                Reference::frac(table, method, "control"),
                c.collisions,
                mm(c.min_clearance_m),
                num(c.successes.authors_system_rise_secs, 1),
                num(c.successes.authors_system_settling_secs, 1),
                num(c.successes.authors_overshoot_pct, 2),
                num(c.all_runs.execution_secs, 1),
                num(c.successes.execution_secs, 1),
            );
        }
        out.push('\n');
        for &method in group.methods() {
            if let Some(c) = study.cell(group, method) {
                let _ = writeln!(out, "- {}: {}", label(method), failures(c));
            }
        }
    }
}

/// Table III's rows (and Table V's).
fn path_rows() -> [Row<crate::paper::PathMeans>; 6] {
    [
        ("Avg. waypoints", "waypoints", 1, |p| p.waypoints),
        (
            "Avg. joint distance between waypoints (rad)",
            "joint_between_waypoints_rad",
            2,
            |p| p.joint_between_waypoints_rad,
        ),
        (
            "Avg. keypoint distance between waypoints (px)",
            "px_between_waypoints",
            1,
            |p| p.px_between_waypoints,
        ),
        (
            "Avg. joint distance over the path (rad)",
            "joint_total_rad",
            2,
            |p| p.joint_total_rad,
        ),
        (
            "Avg. keypoint distance over the path (px)",
            "px_total",
            1,
            |p| p.px_total,
        ),
        (
            "Joint distance per 1000 px (rad)",
            "rad_per_1000_px",
            2,
            |p| p.rad_per_1000_px,
        ),
    ]
}

/// Table V: Table III's measures over the trials parted by the image
/// roadmap's outcome.
fn table5(out: &mut String, study: &Study, r: &Reference) {
    let t = &study.table5;
    let parts = [
        ("image_succeeded", &t.image_succeeded),
        ("image_failed", &t.image_failed),
    ];
    let _ = write!(
        out,
        "\n## Table V: planned paths by the image roadmap's outcome\n\n\
         The obstacle-free and single-obstacle trials, parted by whether the image-space roadmap's run succeeded; each roadmap's paths in those trials.\n\n\
         | | Joint (image succeeded) | Learned (image succeeded) | Image (image succeeded) | Joint (image failed) | Learned (image failed) | Image (image failed) |\n|---|---|---|---|---|---|---|\n| Trials |"
    );
    for (name, p) in parts {
        for k in MetricKind::ALL {
            let v = p.trials as f64;
            let _ = write!(out, " {} |", with_ref(v, 0, r.t5(name, k, "trials")));
        }
    }
    out.push('\n');
    for (row, key, digits, f) in path_rows() {
        let _ = write!(out, "| {row} |");
        for (name, p) in parts {
            for k in MetricKind::ALL {
                let v = p.paths.get(&k).map_or(f64::NAN, f);
                let _ = write!(out, " {} |", with_ref(v, digits, r.t5(name, k, key)));
            }
        }
        out.push('\n');
    }
}

/// A table row: its label, the reference's key, digits, and its value.
type Row<T> = (&'static str, &'static str, usize, fn(&T) -> f64);

fn frac(r: &Rate) -> String {
    format!("{}/{}", r.successes, r.trials)
}

fn method_of(k: MetricKind) -> Method {
    match k {
        MetricKind::Joint => Method::Joint,
        MetricKind::Learned => Method::Learned,
        MetricKind::Image => Method::Image,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_shipped_reference_parses_with_every_table() {
        let r = Reference::paper();
        assert_eq!(r.table1.build_secs["learned"], 766.19);
        assert_eq!(r.table2_mean_joint_distance_rad["learned"], 2.19);
        for g in ["obstacle_free", "obstacles"] {
            for k in ["joint", "learned", "image"] {
                assert_eq!(r.table3[g][k].len(), 6, "{g} {k}");
                assert_eq!(r.table4_5[g][k].len(), 8, "{g} {k}");
            }
        }
        assert_eq!(r.table4_5["obstacles"]["image"]["successes"], 5.0);
        assert_eq!(r.table6["apf"]["control"], [0, 4]);
        assert_eq!(r.table7["image"]["control"], [0, 1]);
        for part in ["image_succeeded", "image_failed"] {
            for k in ["joint", "learned", "image"] {
                assert_eq!(r.table5[part][k].len(), 7, "{part} {k}");
            }
        }
        assert_eq!(r.table5["image_failed"]["image"]["trials"], 8.0);
    }
}
