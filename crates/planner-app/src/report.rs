//! The Markdown report of `experiment paper`: each table beside the paper's.

use serde_json::Value;

const NAMES: [&str; 3] = ["joint", "learned", "image"];

fn num(v: &Value, digits: usize) -> String {
    match v.as_f64() {
        Some(x) if x.is_finite() => format!("{x:.digits$}"),
        _ => "n/a".into(),
    }
}

fn frac(v: &Value) -> String {
    format!(
        "{}/{}",
        v["successes"].as_u64().unwrap_or(0),
        v["trials"].as_u64().unwrap_or(0)
    )
}

/// The report for `results` (the `results.json` document).
pub fn markdown(r: &Value) -> String {
    let mut out = String::new();
    let meta = &r["meta"];
    out.push_str("# The paper's study on the simulated Panda\n\n");
    out.push_str(&format!(
        "{} roadmap nodes, k = {}, seed {}, simulator profile `{}`, keypoint noise {} px during control{}; dataset {}, model {}; {} s in all.\n\
         Paper figures (real Panda) in parentheses. Definitions: `docs/experiments.md`.\n\n",
        meta["nodes"], meta["k"], meta["seed"], meta["sim_profile"].as_str().unwrap_or("limits"), meta["noise_px"],
        if meta["tracked"].as_bool() == Some(false) { ", untracked" } else { ", tracked" }, meta["dataset_checksum"].as_str().unwrap_or("?"),
        meta["model_checksum"].as_str().unwrap_or("?"), num(&meta["secs"], 0)
    ));

    let t1 = &r["table1_times"];
    out.push_str("## Table I: roadmap creation and average query time (s)\n\n| | Joint space | Learned | Image space |\n|---|---|---|---|\n");
    out.push_str(&format!(
        "| Roadmap creation | {} (0.25) | {} (766.19) | {} (0.28) |\n",
        num(&t1["joint"]["build_secs"], 3),
        num(&t1["learned"]["build_secs"], 3),
        num(&t1["image"]["build_secs"], 3)
    ));
    out.push_str(&format!(
        "| Query path | {} (2.422) | {} (3.19) | {} (2.38) |\n",
        num(&t1["joint"]["mean_query_secs"], 5),
        num(&t1["learned"]["mean_query_secs"], 5),
        num(&t1["image"]["mean_query_secs"], 5)
    ));
    if !t1["learned_exact_knn"].is_null() {
        out.push_str(&format!(
            "\nLearned roadmap with exact (all-pairs) k-nearest: {} s for the search; the fast search's recall@25 against it: {}.\n",
            num(&t1["learned_exact_knn"]["knn_secs"], 1), num(&t1["learned_exact_knn"]["fast_recall_at_25"], 3)
        ));
    }
    let t2 = &r["table2_mean_joint_distance_rad"];
    out.push_str("\n## Table II: mean joint distance of 100 random obstacle-free paths (rad)\n\n| Joint space | Learned | Image space |\n|---|---|---|\n");
    out.push_str(&format!(
        "| {} (1.74) | {} (2.19) | {} (3.06) |\n",
        num(&t2["joint"], 2),
        num(&t2["learned"], 2),
        num(&t2["image"], 2)
    ));

    let t3 = &r["table3_paths"];
    let paper3 = [
        ["8", "8", "14", "11", "13", "15"],
        ["0.25", "0.3", "0.32", "0.28", "0.28", "0.35"],
        ["167.99", "174.76", "84.11", "139.53", "129.13", "89.36"],
        ["1.92", "2.27", "4.29", "3.04", "3.46", "5.36"],
        [
            "1222.42", "1278.92", "1157.00", "1532.72", "1569.37", "1361.43",
        ],
        ["1.6", "1.77", "3.79", "1.98", "2.19", "3.9"],
    ];
    let rows3 = [
        ("Avg. waypoints", "waypoints", 1),
        (
            "Avg. joint distance between waypoints (rad)",
            "joint_between_waypoints_rad",
            2,
        ),
        (
            "Avg. keypoint distance between waypoints (px)",
            "px_between_waypoints",
            1,
        ),
        (
            "Avg. joint distance over the path (rad)",
            "joint_total_rad",
            2,
        ),
        ("Avg. keypoint distance over the path (px)", "px_total", 1),
        ("Joint distance per 1000 px (rad)", "rad_per_1000_px", 2),
    ];
    out.push_str("\n## Table III: planned paths, 16 obstacle-free and 10 obstacle queries\n\n| | Joint (free) | Learned (free) | Image (free) | Joint (obst.) | Learned (obst.) | Image (obst.) |\n|---|---|---|---|---|---|---|\n");
    for (row, (label, key, d)) in rows3.iter().enumerate() {
        out.push_str(&format!("| {label} |"));
        for (g, group) in ["obstacle_free", "obstacles"].iter().enumerate() {
            for (i, n) in NAMES.iter().enumerate() {
                out.push_str(&format!(
                    " {} ({}) |",
                    num(&t3[group][n][key], *d),
                    paper3[row][3 * g + i]
                ));
            }
        }
        out.push('\n');
    }

    let t45 = &r["table4_5_control"];
    let paper45 = [
        ["16/16", "16/16", "13/16", "10/10", "10/10", "5/10"],
        ["74.92", "97.53", "94.75", "105.38", "125.38", "90.46"],
        ["94.37", "118.62", "101.99", "118.18", "155.14", "96.44"],
        ["74.86", "97.53", "94.39", "105.02", "125.38", "90.46"],
        ["94.37", "114.02", "99.81", "118.18", "147.14", "94.22"],
        ["1.94", "2.61", "1.89", "1.93", "2.36", "1.35"],
        ["125.17", "148.92", "140.78", "146.02", "201.68", "124.70"],
    ];
    let rows45 = [
        ("System rise time (s)", "system_rise_secs", 1),
        ("System settling time (s)", "system_settling_secs", 1),
        ("End-effector rise time (s)", "ee_rise_secs", 1),
        ("End-effector settling time (s)", "ee_settling_secs", 1),
        ("Overshoot (%)", "overshoot_pct", 2),
        ("Execution time (s)", "execution_secs", 1),
    ];
    out.push_str("\n## Tables IV-V: control on the simulator (adaptive visual servoing)\n\n| | Joint (free) | Learned (free) | Image (free) | Joint (obst.) | Learned (obst.) | Image (obst.) |\n|---|---|---|---|---|---|---|\n");
    out.push_str("| Successful runs |");
    for (g, group) in ["obstacle_free", "obstacles"].iter().enumerate() {
        for (i, n) in NAMES.iter().enumerate() {
            out.push_str(&format!(
                " {} ({}) |",
                frac(&t45[group][n]),
                paper45[0][3 * g + i]
            ));
        }
    }
    out.push('\n');
    for (row, (label, key, d)) in rows45.iter().enumerate() {
        out.push_str(&format!("| {label} |"));
        for (g, group) in ["obstacle_free", "obstacles"].iter().enumerate() {
            for (i, n) in NAMES.iter().enumerate() {
                out.push_str(&format!(
                    " {} ({}) |",
                    num(&t45[group][n][key], *d),
                    paper45[row + 1][3 * g + i]
                ));
            }
        }
        out.push('\n');
    }

    let v = &r["vision"];
    if !v.is_null() {
        out.push_str(&format!(
            "\n## Vision: the Table IV-V trials through the rendered camera\n\n\
             Each run of the learned and image roadmaps again, seeing through the simulator's rendered \
             640x480 camera, the keypoint detector `{}` (confidence >= {}) and the tracker, judged from \
             the simulator's ground truth as every run; {} s.\n\n\
             | | Learned (free) | Image (free) | Learned (obst.) | Image (obst.) |\n|---|---|---|---|---|\n",
            v["detector"].as_str().unwrap_or("?"),
            v["min_confidence"],
            num(&v["secs"], 0)
        ));
        for (label, key) in [
            ("Successful runs, exact keypoints", "exact_successes"),
            ("Successful runs, detected keypoints", "vision_successes"),
        ] {
            out.push_str(&format!("| {label} |"));
            for group in ["obstacle_free", "obstacles"] {
                for n in ["learned", "image"] {
                    let c = &v["control"][n][group];
                    out.push_str(&format!(" {}/{} |", c[key], c["trials"]));
                }
            }
            out.push('\n');
        }
        let mut reasons: std::collections::BTreeMap<String, usize> =
            std::collections::BTreeMap::new();
        for run in v["runs"].as_array().into_iter().flatten() {
            if run["vision_success"].as_bool() == Some(false) {
                let f = run["failure"].as_str().unwrap_or("?");
                *reasons.entry(failure_kind(f)).or_default() += 1;
            }
        }
        if !reasons.is_empty() {
            out.push_str("\nFailures with detected keypoints: ");
            out.push_str(
                &reasons
                    .iter()
                    .map(|(k, n)| format!("{k} ({n})"))
                    .collect::<Vec<_>>()
                    .join("; "),
            );
            out.push_str(".\n");
        }
    }

    let t6 = &r["table6_multi_obstacle"];
    out.push_str("\n## Table VI: four multi-obstacle scenes\n\n| | Planning | Control | System rise (s) | System settling (s) | Overshoot (%) | Execution (s) |\n|---|---|---|---|---|---|---|\n");
    for (name, label, paper) in [
        ("learned", "Learned", ["4/4", "4/4"]),
        ("image", "Image space", ["2/4", "2/2"]),
    ] {
        let c = &t6[name]["control"];
        out.push_str(&format!(
            "| {label} | {}/{} ({}) | {} ({}) | {} | {} | {} | {} |\n",
            t6[name]["planning_successes"],
            t6[name]["planning_trials"],
            paper[0],
            frac(c),
            paper[1],
            num(&c["system_rise_secs"], 1),
            num(&c["system_settling_secs"], 1),
            num(&c["overshoot_pct"], 2),
            num(&c["execution_secs"], 1)
        ));
    }
    out.push_str(&format!(
        "| APF | n/a | {} (0/4) | | | | |\n",
        frac(&t6["apf"]["control"])
    ));

    let t7 = &r["table7_shelf"];
    out.push_str("\n## Table VII: the shelf\n\n| | Planning | Control | Execution (s) |\n|---|---|---|---|\n");
    for (name, label, paper) in [
        ("learned", "Learned", ["1/1", "1/1"]),
        ("image", "Image space", ["1/1", "0/1"]),
    ] {
        let c = &t7[name]["control"];
        out.push_str(&format!(
            "| {label} | {}/1 ({}) | {} ({}) | {} |\n",
            t7[name]["planning_successes"],
            paper[0],
            if c.is_null() { "0/0".into() } else { frac(c) },
            paper[1],
            num(&c["execution_secs"], 1)
        ));
    }
    out.push_str("\n## Fig. 5\n\n`figures/fig5_edge_joint_displacement.png`: the share of roadmap edges by true joint displacement. Scene pictures: `figures/*.png`.\n");
    out
}

/// A failure reason without its numbers and times, to count alike ones
/// (a joint's number stays): "diverged at waypoint 3: error 151.9 px ..."
/// -> "diverged at waypoint #".
fn failure_kind(f: &str) -> String {
    let f = f.strip_prefix("device: ").unwrap_or(f);
    let head = f.split([':', '(', '[']).next().unwrap_or(f);
    let head = head.split(" at t =").next().unwrap_or(head);
    let head = head.split(" for ").next().unwrap_or(head);
    let mut words: Vec<&str> = Vec::new();
    for w in head.split_whitespace() {
        let numeric = w
            .trim_matches(|c: char| !c.is_ascii_digit())
            .parse::<f64>()
            .is_ok()
            && w.chars().any(|c| c.is_ascii_digit());
        words.push(if numeric && words.last() != Some(&"joint") {
            "#"
        } else {
            w
        });
    }
    words.join(" ")
}

#[cfg(test)]
mod tests {
    use super::failure_kind;

    #[test]
    fn failures_of_a_kind_count_together() {
        assert_eq!(
            failure_kind("diverged at waypoint 13: error 65.5 px, best 29.5 px"),
            "diverged at waypoint #"
        );
        assert_eq!(
            failure_kind("device: Panda joint 6 hit its position limit (simulator ground truth)"),
            "Panda joint 6 hit its position limit"
        );
        assert_eq!(
            failure_kind("lost tracking of keypoints [0, 1] for 6 frames in a row at t = 1.0 s"),
            "lost tracking of keypoints"
        );
        assert_eq!(
            failure_kind("timed out at waypoint 18 after 60.1 s (error 26.5 px)"),
            "timed out at waypoint # after # s"
        );
    }
}
