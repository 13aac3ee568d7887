//! [`RunFailure`]: why a planned and servoed run did not reach its goal,
//! typed, for the study's records, the CLI's exit code and the page.
//!
//! The robot was brought to rest whatever the reason. Each failure
//! displays as one sentence, and [`RunFailure::kind`] words it without
//! its numbers and times, so alike failures count together in a report.

use lazy_prm::{NoPathReason, PrmError};
use servo_adaptive::ServoError;

/// Why a run did not reach its goal.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub enum RunFailure {
    /// The planner found no collision-free path (only this counts as a
    /// planning outcome: any other planner error fails the caller).
    NoPath {
        /// Why not, as the planner proved it.
        reason: NoPathReason,
        /// Edge checks the lazy search made.
        edges_checked: usize,
        /// Edges it found in collision.
        edges_invalidated: usize,
    },
    /// The servo stopped: lost tracking, divergence, a time-out, an
    /// ill-conditioned Jacobian, a device fault, an interrupt.
    Servo(ServoError),
    /// The arm touched an obstacle body or the table (the simulator's
    /// 3-D ground truth).
    Contact {
        /// The part of the arm ("link6", "left finger").
        part: String,
        /// The obstacle's name; `None` for the table.
        body: Option<String>,
    },
    /// The arm's keypoint chain crossed an obstacle in the image (the
    /// simulator's true keypoints).
    ChainContact,
    /// A joint reached its position limit (ground truth).
    JointLimit {
        /// Its 0-based index among the arm's joints.
        joint: usize,
    },
    /// The controller finished without the goal within its tolerance.
    GoalNotReached,
    /// A rehearsal (dry run) used up its time: not a fault.
    RehearsalEnded {
        /// How long it ran, seconds.
        secs: f64,
    },
    /// Stopped by the user (Ctrl-C, the page's stop button, the
    /// controlling page went away).
    Interrupted,
}

impl RunFailure {
    /// A servo error, with the step callback's own reason in place of a
    /// [`ServoError::Halted`] when the caller recorded one.
    pub fn of_servo(e: ServoError, halted: Option<RunFailure>) -> Self {
        match (e, halted) {
            (ServoError::Halted(_), Some(why)) => why,
            (ServoError::Interrupted, _) => Self::Interrupted,
            (e, _) => Self::Servo(e),
        }
    }

    /// A planner's error as a run's failure when it is "no path"; any
    /// other planner error is given back.
    ///
    /// # Errors
    /// Every [`PrmError`] but [`PrmError::NoPath`].
    pub fn of_planner(e: PrmError) -> Result<Self, PrmError> {
        match e {
            PrmError::NoPath {
                reason,
                edges_checked,
                edges_invalidated,
            } => Ok(Self::NoPath {
                reason,
                edges_checked,
                edges_invalidated,
            }),
            other => Err(other),
        }
    }

    /// The failure worded without its numbers and times (a joint's number
    /// and the names of what was touched stay): "diverged at waypoint 3:
    /// error 151.9 px ..." is "diverged at waypoint #".
    pub fn kind(&self) -> String {
        match self {
            Self::NoPath { .. } => "planning failed".into(),
            Self::Servo(e) => match e {
                ServoError::LostTracking { .. } => "lost tracking of keypoints".into(),
                ServoError::Diverged { .. } => "diverged at waypoint #".into(),
                ServoError::RanAway { .. } => "ran away from waypoint #".into(),
                ServoError::Timeout { .. } => "timed out at waypoint # after # s".into(),
                ServoError::IllConditioned { .. } => "ill-conditioned Jacobian".into(),
                ServoError::Device(m) => words_without_numbers(m),
                ServoError::Interrupted => "interrupted by the user".into(),
                ServoError::RecordingEnded => "the recording has ended".into(),
                ServoError::Halted(_) => "halted".into(),
                ServoError::Invalid(_) => "invalid input".into(),
                other => words_without_numbers(&other.to_string()),
            },
            Self::Contact { part, body } => format!("the arm's {part} touched {}", touched(body)),
            Self::ChainContact => {
                "the arm's keypoint chain touched an obstacle in the image".into()
            }
            Self::JointLimit { joint } => {
                format!("Panda joint {} hit its position limit", joint + 1)
            }
            Self::GoalNotReached => "goal not reached".into(),
            Self::RehearsalEnded { .. } => "the dry run ended".into(),
            Self::Interrupted => "interrupted by the user".into(),
        }
    }

    /// Whether a device failed (a robot or camera fault, not the
    /// controller's own stop): a rehearsal that ends so has failed.
    pub fn is_device(&self) -> bool {
        matches!(self, Self::Servo(ServoError::Device(_)))
    }
}

fn touched(body: &Option<String>) -> String {
    match body {
        Some(b) => format!("obstacle {b:?}"),
        None => "the table".into(),
    }
}

impl std::fmt::Display for RunFailure {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::NoPath {
                reason,
                edges_checked,
                edges_invalidated,
            } => write!(
                f,
                "planning failed: no path: {reason} ({edges_checked} edges checked, {edges_invalidated} invalidated)"
            ),
            Self::Servo(e) => write!(f, "{e}"),
            Self::Contact { part, body } => {
                write!(f, "the arm's {part} touched {} (3-D ground truth)", touched(body))
            }
            Self::ChainContact => f.write_str(
                "the arm's keypoint chain touched an obstacle in the image (simulator ground truth)",
            ),
            Self::JointLimit { joint } => write!(
                f,
                "Panda joint {} hit its position limit (simulator ground truth)",
                joint + 1
            ),
            Self::GoalNotReached => f.write_str("goal not reached"),
            Self::RehearsalEnded { secs } => write!(f, "the dry run ended after {secs} s"),
            Self::Interrupted => f.write_str("interrupted by the user"),
        }
    }
}

impl std::error::Error for RunFailure {}

/// Serialises an optional failure as its sentence (the JSON outputs keep
/// their `"failure": "..."` field).
pub(crate) fn as_sentence<S: serde::Serializer>(
    f: &Option<RunFailure>,
    s: S,
) -> Result<S::Ok, S::Error> {
    match f {
        Some(f) => s.serialize_some(&f.to_string()),
        None => s.serialize_none(),
    }
}

/// Free text (a device's message) without its numbers: a word that starts
/// with a digit, after a sign or bracket, is `#`, except a joint's number;
/// the text ends at its first `:`, `(` or `[`, or " at t =", or " for ".
pub fn words_without_numbers(text: &str) -> String {
    let head = text.split([':', '(', '[']).next().unwrap_or(text);
    let head = head.split(" at t =").next().unwrap_or(head);
    let head = head.split(" for ").next().unwrap_or(head);
    let mut words: Vec<&str> = Vec::new();
    for w in head.split_whitespace() {
        let numeric = w
            .trim_start_matches(['-', '+', '(', '['])
            .starts_with(|c: char| c.is_ascii_digit());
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
    use super::*;

    fn all() -> Vec<RunFailure> {
        vec![
            RunFailure::NoPath {
                reason: NoPathReason::Blocked,
                edges_checked: 12,
                edges_invalidated: 3,
            },
            RunFailure::Servo(ServoError::Diverged {
                waypoint: 13,
                error_px: 65.5,
                best_px: 29.5,
                secs: 2.0,
            }),
            RunFailure::Servo(ServoError::RanAway {
                waypoint: 4,
                error_px: 412.0,
                best_px: 61.0,
                secs: 1.0,
            }),
            RunFailure::Servo(ServoError::Timeout {
                waypoint: 18,
                secs: 60.1,
                error_px: 26.5,
            }),
            RunFailure::Servo(ServoError::LostTracking {
                missing: vec![0, 1],
                frames: 6,
                t_secs: 1.0,
            }),
            RunFailure::Servo(ServoError::IllConditioned {
                condition: 1.5e9,
                t_secs: 27.0,
            }),
            RunFailure::Servo(ServoError::Device(
                "frame 3 is 1x1, the recording started at 640x480".into(),
            )),
            RunFailure::Contact {
                part: "left finger".into(),
                body: Some("ball".into()),
            },
            RunFailure::Contact {
                part: "hand".into(),
                body: None,
            },
            RunFailure::ChainContact,
            RunFailure::JointLimit { joint: 5 },
            RunFailure::GoalNotReached,
        ]
    }

    #[test]
    fn numbers_and_times_leave_the_words() {
        assert_eq!(
            words_without_numbers("diverged at waypoint 13: error 65.5 px, best 29.5 px"),
            "diverged at waypoint #"
        );
        assert_eq!(
            words_without_numbers("Panda joint 6 hit its position limit (simulator ground truth)"),
            "Panda joint 6 hit its position limit"
        );
        assert_eq!(
            words_without_numbers(
                "lost tracking of keypoints [0, 1] for 6 frames in a row at t = 1.0 s"
            ),
            "lost tracking of keypoints"
        );
        assert_eq!(
            words_without_numbers("timed out at waypoint 18 after 60.1 s (error 26.5 px)"),
            "timed out at waypoint # after # s"
        );
        assert_eq!(
            words_without_numbers(
                "the arm's link4 touched obstacle \"back ball\" (3-D ground truth)"
            ),
            "the arm's link4 touched obstacle \"back ball\""
        );
        assert_eq!(
            words_without_numbers("diverged at waypoint -3"),
            "diverged at waypoint #"
        );
    }

    /// The kinds are the sentences' words without their numbers: the
    /// report's counts of alike failures are what they were when the
    /// kinds were read back from the sentences.
    #[test]
    fn a_kind_is_its_sentence_without_numbers() {
        for f in all() {
            let sentence = f.to_string();
            let from_words =
                words_without_numbers(sentence.strip_prefix("device: ").unwrap_or(&sentence));
            assert_eq!(f.kind(), from_words, "{sentence}");
        }
        assert_eq!(
            RunFailure::JointLimit { joint: 5 }.kind(),
            "Panda joint 6 hit its position limit"
        );
    }

    #[test]
    fn a_halt_takes_the_callers_reason() {
        let halted = RunFailure::of_servo(
            ServoError::Halted("a contact".into()),
            Some(RunFailure::ChainContact),
        );
        assert_eq!(halted, RunFailure::ChainContact);
        assert_eq!(
            RunFailure::of_servo(ServoError::Interrupted, None),
            RunFailure::Interrupted
        );
        assert!(RunFailure::Servo(ServoError::Device("x".into())).is_device());
        assert!(!RunFailure::RehearsalEnded { secs: 10.0 }.is_device());
    }
}
