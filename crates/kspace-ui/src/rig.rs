//! The page on a rig: a camera that gives pictures (seen through a keypoint
//! detector) and a robot, real or rehearsing. The devices live on a worker
//! thread of their own for the page's whole life (so they need not be
//! `Send`, and a real arm keeps one connection); the page's requests reach
//! it as jobs. Between jobs a live camera keeps being read, so the page
//! shows what it sees now; a recording is read only when asked, so a
//! rehearsal does not run it out while the page waits.
//!
//! Whatever ends a run (the goal, a fault, STOP, the page going away, the
//! server shutting down), the worker commands zero velocity and stops the
//! robot before it reports the end; when the page is gone the worker's
//! queue closes and it stops the robot once more on its way out.

use std::sync::mpsc::{self, Receiver, RecvTimeoutError, Sender};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use collision_polygon::PolygonChecker;
use kspace_study::rig_run::{RigRun, START_FRAMES, first_complete, follow_on_rig};
use kspace_study::sim_run::Controller;
use kspace_types::{
    BoxError, DryRun, ImageState, Interrupt, Interruptible, KeypointCamera, LatestFrame, Rig,
    VelocityRobot,
};
use servo_adaptive::{ServoConfig, StepLog};

use crate::error::PageError;

/// The devices the worker drives, as the opener makes them.
pub struct RigDevices {
    /// The robot (its own safety layer included).
    pub robot: Box<dyn VelocityRobot>,
    /// The camera with its detector (and tracker), whose frames are teed
    /// into the [`RigConfig::latest`] the page shows.
    pub camera: Box<dyn KeypointCamera>,
}

/// Opens the devices, on the worker thread.
pub type Opener = Box<dyn FnOnce() -> Result<RigDevices, BoxError> + Send>;

/// Whether runs move a real arm.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Motion {
    /// The robot is real: every run needs the user's confirmation.
    Real,
    /// A rehearsal: the controller's commands are checked and logged,
    /// never sent ([`DryRun`]), and a run ends after `secs` seconds.
    Rehearsal {
        /// How long a rehearsal lasts, seconds of the controller's clock.
        secs: f64,
    },
}

/// How the page's rig is set up.
pub struct RigConfig {
    /// The robot, in words (`"franka:172.16.0.2"`).
    pub robot: String,
    /// The camera, in words (`"realsense"`, `"frames:rec/"`).
    pub camera: String,
    /// Real or rehearsal.
    pub motion: Motion,
    /// The camera streams (read it between jobs); `false` for a recording.
    pub live: bool,
    /// Where the camera's frames are teed ([`kspace_types::TeeFrames`]).
    pub latest: LatestFrame,
    /// Opens the robot and camera.
    pub open: Opener,
}

/// What the camera saw last.
#[derive(Debug, Clone, Default)]
pub struct Seen {
    /// Every keypoint, when the last observation saw them all.
    pub state: Option<ImageState>,
    /// The keypoints it missed.
    pub missing: Vec<usize>,
    /// The camera's last fault, if its last read failed.
    pub error: Option<String>,
}

/// A run for the worker.
pub(crate) struct RunJob {
    pub path: Vec<ImageState>,
    pub checker: PolygonChecker,
    pub cfg: ServoConfig,
    pub interrupt: Interrupt,
    pub on_step: Box<dyn FnMut(&StepLog) + Send>,
    /// Called with how the run ended and whether the robot was then
    /// stopped (its `stop` succeeded).
    pub done: Box<dyn FnOnce(crate::Result<RigRun>, bool) + Send>,
}

enum Job {
    Look(Sender<Result<ImageState, String>>),
    Run(Box<RunJob>),
}

/// The handle on the worker.
pub(crate) struct RigWorker {
    jobs: Mutex<Option<Sender<Job>>>,
    thread: Mutex<Option<std::thread::JoinHandle<()>>>,
    seen: Arc<Mutex<Seen>>,
    pub latest: LatestFrame,
    pub robot: String,
    pub camera: String,
    pub motion: Motion,
    pub live: bool,
}

/// How often a live camera is read between jobs.
const LIVE_PERIOD: Duration = Duration::from_millis(100);

impl RigWorker {
    /// Starts the worker, opens the devices there and reads the camera's
    /// image size and keypoint count.
    ///
    /// # Errors
    /// The devices cannot be opened (the opener's error).
    pub fn start(cfg: RigConfig) -> crate::Result<(Self, [u32; 2], usize)> {
        let (tx, rx) = mpsc::channel();
        let (ready_tx, ready_rx) = mpsc::channel();
        let seen = Arc::new(Mutex::new(Seen::default()));
        let worker_seen = Arc::clone(&seen);
        let (live, motion, open) = (cfg.live, cfg.motion, cfg.open);
        let thread = std::thread::Builder::new()
            .name("kspace-ui rig".into())
            .spawn(move || {
                let mut dev = match open() {
                    Ok(d) => d,
                    Err(e) => {
                        let _ = ready_tx.send(Err(e));
                        return;
                    }
                };
                let _ = ready_tx.send(Ok((dev.camera.image_size_px(), dev.camera.n_keypoints())));
                work(&mut dev, &rx, &worker_seen, live, motion);
                if let Err(e) = dev.robot.stop() {
                    tracing::error!("stopping the robot as the page closed: {e}");
                }
            })
            .map_err(PageError::Server)?;
        let (size, n) = match ready_rx.recv() {
            Ok(Ok(v)) => v,
            Ok(Err(e)) => {
                let _ = thread.join();
                return Err(PageError::Open {
                    robot: cfg.robot,
                    camera: cfg.camera,
                    source: e,
                });
            }
            Err(_) => return Err(PageError::RigThread),
        };
        Ok((
            Self {
                jobs: Mutex::new(Some(tx)),
                thread: Mutex::new(Some(thread)),
                seen,
                latest: cfg.latest,
                robot: cfg.robot,
                camera: cfg.camera,
                motion,
                live,
            },
            size,
            n,
        ))
    }

    fn send(&self, job: Job) -> Result<(), String> {
        let jobs = self
            .jobs
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        match jobs.as_ref() {
            Some(tx) => tx
                .send(job)
                .map_err(|_| "the rig's thread has ended".to_owned()),
            None => Err("the rig is closed".to_owned()),
        }
    }

    /// What the camera saw last.
    pub fn seen(&self) -> Seen {
        self.seen
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
            .clone()
    }

    /// A fresh observation in which every keypoint is seen (waits for up
    /// to [`START_FRAMES`] frames; behind a run in progress).
    ///
    /// # Errors
    /// The camera's fault, or no complete observation.
    pub fn look(&self) -> Result<ImageState, String> {
        let (tx, rx) = mpsc::channel();
        self.send(Job::Look(tx))?;
        rx.recv()
            .map_err(|_| "the rig's thread ended while looking".to_owned())?
    }

    /// Queues a run; its `done` is called when it has ended and the robot
    /// is at rest.
    ///
    /// # Errors
    /// The worker has ended.
    pub fn run(&self, job: RunJob) -> Result<(), String> {
        self.send(Job::Run(Box::new(job)))
    }

    /// Closes the queue and waits for the worker to stop the robot and
    /// end (after the job in progress, which the caller has interrupted).
    pub fn close(&self) {
        drop(
            self.jobs
                .lock()
                .unwrap_or_else(std::sync::PoisonError::into_inner)
                .take(),
        );
        let thread = self
            .thread
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
            .take();
        if let Some(t) = thread {
            let _ = t.join();
        }
    }
}

fn work(
    dev: &mut RigDevices,
    jobs: &Receiver<Job>,
    seen: &Mutex<Seen>,
    live: bool,
    motion: Motion,
) {
    let record = |s: Seen| {
        *seen
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner) = s;
    };
    loop {
        let job = if live {
            match jobs.recv_timeout(LIVE_PERIOD) {
                Ok(j) => Some(j),
                Err(RecvTimeoutError::Timeout) => None,
                Err(RecvTimeoutError::Disconnected) => return,
            }
        } else {
            match jobs.recv() {
                Ok(j) => Some(j),
                Err(_) => return,
            }
        };
        match job {
            None => record(match dev.camera.capture() {
                Ok(obs) => Seen {
                    state: obs.complete_state(),
                    missing: obs.missing(),
                    error: None,
                },
                Err(e) => Seen {
                    error: Some(e.to_string()),
                    ..Seen::default()
                },
            }),
            Some(Job::Look(reply)) => {
                let r = first_complete(&mut dev.camera, START_FRAMES).map_err(|e| format!("{e:#}"));
                record(match &r {
                    Ok(s) => Seen {
                        state: Some(s.clone()),
                        ..Seen::default()
                    },
                    Err(e) => Seen {
                        error: Some(e.clone()),
                        ..Seen::default()
                    },
                });
                let _ = reply.send(r);
            }
            Some(Job::Run(mut job)) => {
                // A panic in the controller, a detector or a backend still
                // ends in a stopped robot and a reported end.
                let result = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                    drive(dev, &mut job, motion)
                }))
                .unwrap_or_else(|panic| {
                    let what = panic
                        .downcast_ref::<&str>()
                        .map(|s| (*s).to_owned())
                        .or_else(|| panic.downcast_ref::<String>().cloned())
                        .unwrap_or_default();
                    Err(PageError::Panicked(what))
                });
                // Zero velocity, whatever ended the run (the controller
                // does so too; a second stop costs nothing).
                let stopped = dev.robot.stop();
                let at_rest = stopped.is_ok();
                let result = match (result, stopped) {
                    (Ok(r), Ok(())) => Ok(r),
                    (Ok(_), Err(e)) => Err(PageError::Stop(e)),
                    (Err(e), Ok(())) => Err(e),
                    (Err(e), Err(s)) => Err(PageError::RunAndStop {
                        run: Box::new(e),
                        stop: s,
                    }),
                };
                (job.done)(result, at_rest);
            }
        }
    }
}

fn drive(dev: &mut RigDevices, job: &mut RunJob, motion: Motion) -> crate::Result<RigRun> {
    let (robot, dry_run_secs): (Box<dyn VelocityRobot + '_>, _) = match motion {
        Motion::Real => (Box::new(&mut dev.robot), None),
        Motion::Rehearsal { secs } => (Box::new(DryRun::new(&mut dev.robot)), Some(secs)),
    };
    let mut rig = Interruptible::new(
        Rig {
            robot,
            camera: &mut dev.camera,
        },
        job.interrupt.clone(),
    );
    let on_step = &mut job.on_step;
    follow_on_rig(
        &mut rig,
        &job.path,
        &job.checker,
        Controller::Servo,
        &job.cfg,
        dry_run_secs,
        &mut |s| on_step(s),
    )
    .map_err(PageError::from)
}
