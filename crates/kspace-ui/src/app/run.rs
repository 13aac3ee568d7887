//! A run: its confirmation for a real arm, its start on the simulator or
//! the rig, its live steps, its end, a stop, and the shutdown.

use super::*;

impl App {
    /// The controlling page confirms that the plan may move the real arm:
    /// a one-time confirmation, bound to this page and this plan, that
    /// [`App::start_run`] takes within
    /// [`crate::security::CONFIRMATION_SECS`]. Only a run of a real arm
    /// needs one.
    ///
    /// # Errors
    /// No plan, no real arm to confirm a run of, a watching page, a run
    /// in progress.
    pub fn confirm_run(&self, client: Option<&str>) -> Result<RunConfirmation, UiError> {
        let real = self.rig().is_some_and(|w| w.motion == Motion::Real);
        let mut inner = self.lock();
        self.require_control(&inner, client)?;
        Self::require_idle(&inner)?;
        if !real {
            return Err(UiError::Refused(
                "this run moves no real robot: it needs no confirmation".into(),
            ));
        }
        let Some(plan) = &inner.plan else {
            return Err(UiError::Refused("plan a path first".into()));
        };
        let page = client.unwrap_or_default();
        let c = Confirmation::new(page, &plan.id).map_err(UiError::Internal)?;
        let answer = RunConfirmation {
            confirmation: c.nonce.clone(),
            plan: plan.id.clone(),
            expires_in_secs: crate::security::CONFIRMATION_SECS,
        };
        inner.confirmation = Some(c);
        Ok(answer)
    }

    /// Starts servoing the arm along the plan: the simulated arm paced in
    /// real time (times the speed factor) on a thread of its own, or the
    /// rig's robot on the rig's worker (a real arm only with this page's
    /// fresh `confirmation` of this plan, from [`App::confirm_run`], used
    /// up by the run); every step goes to the pages as a `step` event and
    /// the end as `run_end`.
    ///
    /// # Errors
    /// No plan, a plan from where the arm no longer is, an unconfirmed run
    /// of a real robot, a watching page, a run in progress.
    pub fn start_run(
        self: &Arc<Self>,
        client: Option<&str>,
        confirmation: Option<&str>,
    ) -> Result<Started, UiError> {
        // The plan a real arm's run was confirmed for.
        let mut confirmed_plan = None;
        if let Some(w) = self.rig() {
            {
                let mut inner = self.lock();
                self.require_control(&inner, client)?;
                Self::require_idle(&inner)?;
                if w.motion == Motion::Real {
                    let plan = inner
                        .plan
                        .as_ref()
                        .map(|p| p.id.clone())
                        .unwrap_or_default();
                    // Used up whatever comes of it: a confirmation moves
                    // the arm once.
                    let held = inner.confirmation.take();
                    let confirmed = match (held, confirmation) {
                        (Some(c), Some(nonce)) => {
                            c.confirms(nonce, client.unwrap_or_default(), &plan)
                        }
                        _ => false,
                    };
                    if confirmed {
                        confirmed_plan = Some(plan);
                    } else {
                        return Err(UiError::Refused(format!(
                            "this run moves the real robot ({}): confirm it first, for this plan, from this page (the page asks; the API takes POST /api/run/confirm, then {{\"confirm\": \"<its confirmation>\"}} within {} s)",
                            w.robot,
                            crate::security::CONFIRMATION_SECS
                        )));
                    }
                }
            }
            self.look_again()?;
        }
        let mut inner = self.lock();
        self.require_control(&inner, client)?;
        Self::require_idle(&inner)?;
        Self::require_seen(&inner)?;
        let Some(plan) = inner.plan.clone() else {
            return Err(UiError::Refused("plan a path first".into()));
        };
        if confirmed_plan.as_ref().is_some_and(|id| *id != plan.id) {
            return Err(UiError::Refused(
                "the plan changed since the run was confirmed: confirm it again".into(),
            ));
        }
        if !self.plan_starts_at(&plan, &inner.observed) {
            return Err(UiError::Refused(
                "the arm moved since this path was planned: plan again".into(),
            ));
        }
        let path: Vec<ImageState> = plan
            .waypoints
            .iter()
            .map(|w| ImageState::new(w))
            .collect::<Result<_, _>>()
            .map_err(internal)?;
        let scene = inner.scene.clone();
        let checker = self.checker(&scene)?;
        let interrupt = Interrupt::new();
        let n = path.len();
        let thread = match self.rig() {
            Some(w) => {
                self.start_rig_run(w, path, checker, interrupt.clone())?;
                None
            }
            None => {
                let joints = JointVector::try_from(inner.moving_q.clone()).map_err(internal)?;
                let start = Sample {
                    image: inner.observed.clone(),
                    joints_rad: Some(joints),
                };
                let judge = judge_of(&scene).map_err(|e| UiError::BadInput(e.to_string()))?;
                let app = Arc::clone(self);
                let stop = interrupt.clone();
                Some(
                    std::thread::Builder::new()
                        .name("kspace-ui run".into())
                        .spawn(move || app.run_thread(&start, &path, &checker, judge, stop))
                        .map_err(internal)?,
                )
            }
        };
        inner.run = Some(Running { interrupt, thread });
        drop(inner);
        self.broadcast_status("running");
        self.broadcast(&Event::RunStart { waypoints: n });
        Ok(Started {
            started: true,
            waypoints: n,
        })
    }

    /// Queues the run on the rig's worker: steps paced in real time when
    /// rehearsing (a recording is read as fast as asked), as the robot's
    /// own clock paces them otherwise.
    pub(super) fn start_rig_run(
        self: &Arc<Self>,
        w: &RigWorker,
        path: Vec<ImageState>,
        checker: PolygonChecker,
        interrupt: Interrupt,
    ) -> Result<(), UiError> {
        let n_waypoints = path.len();
        let rehearsal = matches!(w.motion, Motion::Rehearsal { .. });
        let speed = self.world.speed;
        let t0 = Instant::now();
        let pace = interrupt.clone();
        let app = Arc::clone(self);
        let on_step = Box::new(move |step: &StepLog| {
            if rehearsal {
                let due = Duration::from_secs_f64((step.t_secs / speed).max(0.0));
                // The time left read once a turn: read twice, the second
                // can be past `due` (a subtraction that panicked).
                loop {
                    let left = due.saturating_sub(t0.elapsed());
                    if pace.is_triggered() || left.is_zero() {
                        break;
                    }
                    std::thread::sleep(left.min(Duration::from_millis(20)));
                }
            }
            app.lock().qdot_rad_s = step.qdot_rad_s.clone();
            app.broadcast_step(step, n_waypoints);
        });
        let app = Arc::clone(self);
        let stop = interrupt.clone();
        let done = Box::new(move |r: crate::Result<RigRun>, at_rest: bool| {
            app.on_rig_end(r, stop.is_triggered(), at_rest);
        });
        w.run(RunJob {
            path,
            checker,
            cfg: self.world.servo.clone(),
            interrupt,
            on_step,
            done,
        })
        .map_err(UiError::Internal)
    }

    pub(super) fn broadcast_step(&self, step: &StepLog, n_waypoints: usize) {
        self.broadcast(&Event::Step {
            t: step.t_secs,
            waypoint: step.waypoint,
            n_waypoints,
            error_px: finite(step.error_px),
            ee_error_px: finite(step.ee_error_px),
            qdot: step.qdot_rad_s.clone(),
            keypoints: step.state.points().collect(),
        });
    }

    /// A rig run ended and its robot was stopped (`at_rest`) or stopping
    /// failed.
    pub(super) fn on_rig_end(&self, result: crate::Result<RigRun>, stopped: bool, at_rest: bool) {
        let Some(w) = self.rig() else {
            return;
        };
        let rehearsal = match w.motion {
            Motion::Rehearsal { secs } => Some(secs),
            Motion::Real => None,
        };
        let (summary, finished) = match result {
            Ok(run) => {
                let outcome = RigOutcome::of(&run, self.world.servo.rate_hz, &w.robot, &w.camera);
                let rehearsed = rehearsal.is_some()
                    && matches!(
                        run.failure,
                        Some(kspace_study::RunFailure::RehearsalEnded { .. })
                    );
                let failure = if stopped {
                    Some("stopped from the page".to_owned())
                } else if rehearsed {
                    Some(format!(
                        "the rehearsal ended after {:.0} s (commands checked, never sent)",
                        rehearsal.unwrap_or_default()
                    ))
                } else {
                    outcome.failure.as_ref().map(ToString::to_string)
                };
                let summary = RunSummary {
                    success: outcome.success && !stopped,
                    failure,
                    rehearsal: rehearsal.is_some(),
                    final_error_px: finite(run.log.final_error_px()),
                    waypoints_reached: Some(outcome.waypoints_reached),
                    waypoints: Some(outcome.waypoints),
                    execution_secs: Some(outcome.metrics.execution_secs),
                    held_frames: Some(outcome.held_frames),
                    at_rest,
                    ..RunSummary::default()
                };
                let csv = csv_bytes(&run.log, None).unwrap_or_default();
                let json = serde_json::to_vec_pretty(&outcome).unwrap_or_default();
                if let Some(s) = run.log.steps.last() {
                    self.lock().observed = s.state.clone();
                }
                (summary.clone(), Some(Finished { summary, csv, json }))
            }
            Err(e) => (
                RunSummary {
                    failure: Some(format!("{e:#}")),
                    at_rest,
                    ..RunSummary::default()
                },
                None,
            ),
        };
        let mut inner = self.lock();
        inner.run = None;
        if at_rest {
            inner.qdot_rad_s = vec![0.0; inner.qdot_rad_s.len()];
        }
        if let Some(f) = finished {
            inner.last_run = Some(f);
        }
        drop(inner);
        self.broadcast(&Event::RunEnd { summary });
        self.broadcast_status("the run ended");
    }

    pub(super) fn run_thread(
        self: &Arc<Self>,
        start: &Sample,
        path: &[ImageState],
        checker: &PolygonChecker,
        judge: kspace_sim::panda::judge::Judge,
        interrupt: Interrupt,
    ) {
        let t0 = Instant::now();
        let speed = self.world.speed;
        let app = Arc::clone(self);
        let pace = interrupt.clone();
        let observer = StepObserver(Arc::new(move |s: &LiveStep<'_>| {
            // Real time (times the speed factor), waking early for a stop.
            let due = Duration::from_secs_f64((s.step.t_secs / speed).max(0.0));
            while !pace.is_triggered() {
                let now = t0.elapsed();
                if now >= due {
                    break;
                }
                std::thread::sleep((due - now).min(Duration::from_millis(20)));
            }
            app.on_step(s);
        }));
        let vision = match &self.eyes {
            Eyes::Sim {
                vision: Some((v, _)),
                ..
            } => Some(v.clone()),
            _ => None,
        };
        let opts = SimRunOptions {
            interrupt: Some(interrupt.clone()),
            vision,
            profile: self.world.profile,
            judge: Some(Arc::new(judge)),
            observer: Some(observer),
            ..SimRunOptions::default()
        };
        let result = simulate_with(
            start,
            path,
            checker,
            Controller::Servo,
            self.world.sim.noise_px,
            self.world.sim.seed,
            &self.world.servo,
            &opts,
        );
        self.on_run_end(result, interrupt.is_triggered());
    }

    pub(super) fn on_step(&self, s: &LiveStep<'_>) {
        {
            let mut inner = self.lock();
            inner.q_rad = *s.true_q_rad;
            inner.qdot_rad_s = s.true_qdot_rad_s.to_vec();
        }
        self.broadcast_step(s.step, s.n_waypoints);
    }

    pub(super) fn on_run_end(
        &self,
        result: Result<kspace_study::sim_run::RunOutcome, kspace_study::StudyError>,
        stopped: bool,
    ) {
        let moving: Vec<usize> = self.world.sim.moving_joints.clone();
        let (summary, finished, rest) = match result {
            Ok(o) => {
                let peak = o
                    .final_qdot_rad_s
                    .iter()
                    .fold(0.0f64, |m, v| m.max(v.abs()));
                let failure = if stopped {
                    Some("stopped from the page".to_owned())
                } else {
                    o.failure.as_ref().map(ToString::to_string)
                };
                let summary = RunSummary {
                    success: o.success && !stopped,
                    failure,
                    rehearsal: false,
                    final_error_px: finite(o.final_error_px),
                    waypoints_reached: Some(o.waypoints_reached),
                    waypoints: Some(o.waypoints),
                    execution_secs: Some(o.metrics.execution_secs),
                    held_frames: None,
                    min_clearance_m: finite(o.min_clearance_m),
                    nearest: Some(o.nearest.clone()),
                    collided: Some(o.collided),
                    final_qdot_rad_s: Some(o.final_qdot_rad_s.clone()),
                    at_rest: peak < 1e-6,
                };
                let csv = csv_bytes(&o.log, Some(&o.true_joints_rad)).unwrap_or_default();
                let json = serde_json::to_vec_pretty(&o).unwrap_or_default();
                let q: Vec<f64> = moving.iter().map(|&j| o.final_q_rad[j]).collect();
                (
                    summary.clone(),
                    Some(Finished { summary, csv, json }),
                    Some((q, o.final_q_rad, o.final_qdot_rad_s)),
                )
            }
            Err(e) => (
                RunSummary {
                    failure: Some(format!("the run could not start: {e:#}")),
                    at_rest: true,
                    ..RunSummary::default()
                },
                None,
                None,
            ),
        };
        // Where the arm came to rest, as the camera sees it.
        let seen = rest.as_ref().map(|(q, _, _)| self.look(q)).transpose();
        let mut inner = self.lock();
        let thread = inner.run.take().and_then(|mut r| r.thread.take());
        drop(thread); // this thread itself: nothing to join
        match rest {
            Some((q, q_rad, qdot)) => {
                inner.moving_q = q;
                inner.q_rad = q_rad;
                inner.qdot_rad_s = qdot;
                // Unseen, the frame still shows the pose; plans wait for a
                // placement.
                match seen {
                    Ok(Some((observed, _))) => inner.observed = observed,
                    _ => inner.lost_sight = true,
                }
            }
            None => {
                // The run never started: the frame shows the arm at rest.
                let q = inner.moving_q.clone();
                if let Ok((_, q_rad)) = self.look(&q) {
                    inner.q_rad = q_rad;
                }
            }
        }
        if let Some(f) = finished {
            inner.last_run = Some(f);
        }
        drop(inner);
        self.broadcast(&Event::RunEnd { summary });
        self.broadcast_status("the run ended");
    }

    /// Stops the run in progress at its next control step (any page may:
    /// stopping is always safe).
    pub fn stop(&self) -> Stopping {
        let inner = self.lock();
        match &inner.run {
            Some(r) => {
                r.interrupt.trigger();
                Stopping {
                    stopping: true,
                    message: None,
                }
            }
            None => Stopping {
                stopping: false,
                message: Some("nothing is running; the arm is at rest".into()),
            },
        }
    }

    /// Stops any run and waits (up to `wait`) for the arm to be at rest:
    /// for the server's own shutdown.
    pub fn shutdown(&self, wait: Duration) -> bool {
        let thread = {
            let mut inner = self.lock();
            inner.run.as_mut().and_then(|r| {
                r.interrupt.trigger();
                r.thread.take()
            })
        };
        let t0 = Instant::now();
        if let Some(t) = thread {
            while !t.is_finished() && t0.elapsed() < wait {
                std::thread::sleep(Duration::from_millis(10));
            }
            if !t.is_finished() {
                return false;
            }
            let _ = t.join();
        }
        // The run thread (or the rig's worker) clears the run once it has
        // brought the arm to rest.
        while self.lock().run.is_some() && t0.elapsed() < wait {
            std::thread::sleep(Duration::from_millis(10));
        }
        let rested = self.lock().run.is_none();
        if rested && let Some(w) = self.rig() {
            w.close();
        }
        rested
    }

    /// The last run's log (CSV) and outcome (JSON).
    ///
    /// # Errors
    /// [`UiError::Refused`] before the first run.
    pub fn last_run(&self) -> Result<Finished, UiError> {
        self.lock()
            .last_run
            .clone()
            .ok_or_else(|| UiError::Refused("no run has finished yet".into()))
    }
}
