//! The soft arm's description ([`SoftArmConfig`]) and the MuJoCo model it
//! makes ([`mjcf`]): a planar chain of short capsules hanging from a
//! mount, joined by hinges with springs and damping, bent by antagonistic
//! tendon pairs.

use serde::{Deserialize, Serialize};

use super::SoftArmError;

/// A planar continuum arm: `sections` sections of `segments_per_section`
/// segments each, hanging from a mount at `mount_height_m` and bending in
/// the world's x-z plane (hinges about y).
///
/// The chain is the lumped model of a beam: the first hinge sits half a
/// segment below the mount, the others one segment apart, and the tip half
/// a segment past the last; with joint stiffness `EI / segment length`, a
/// tip load deflects it as an Euler-Bernoulli cantilever of bending
/// stiffness `EI` to within `1/(4 N^2)` (N segments) for small loads.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SoftArmConfig {
    /// Sections, each bent by its own tendon pair (one actuator input).
    pub sections: usize,
    /// Segments (hinges) in each section.
    pub segments_per_section: usize,
    /// Length of the arm from mount to tip, m.
    pub length_m: f64,
    /// Height of the mount above the table, m.
    pub mount_height_m: f64,
    /// Tube radius at the mount and at the tip, m (tapered in between).
    pub radius_m: [f64; 2],
    /// Density of the tube, kg/m^3 (silicone about 1100).
    pub density_kg_m3: f64,
    /// Bending stiffness EI of each section, N m^2.
    pub bending_stiffness_nm2: Vec<f64>,
    /// Joint damping, N m s/rad.
    pub damping_nms: f64,
    /// Largest bend of one hinge, rad (the tube's own limit).
    pub hinge_limit_rad: f64,
    /// Distance of the tendons from the tube's axis, m.
    pub tendon_offset_m: f64,
    /// Coulomb friction of each tendon in its sheath, N.
    pub tendon_friction_n: f64,
    /// Play in each section's drive, m: on reversing, the spool takes up
    /// this much before it moves the tendons again (backlash hysteresis).
    pub tendon_backlash_m: f64,
    /// Tendon shortening both tendons of a pair hold at zero command, m
    /// (a tendon whose target exceeds its length goes slack: it only pulls).
    pub pretension_m: f64,
    /// Stiffness of the tendon drives, N/m.
    pub drive_stiffness_n_m: f64,
    /// Largest pull of a tendon, N.
    pub max_tension_n: f64,
    /// Time constant of the tendon drives, s.
    pub drive_time_constant_secs: f64,
    /// Gravity on (the arm sags by its pose) or off (validation).
    pub gravity: bool,
    /// Tendons and drives in the model (off: the bare beam, validation).
    pub actuated: bool,
    /// A marker every this many segments, from the mount to the tip.
    pub marker_every: usize,
    /// Physics time step, s.
    pub timestep_secs: f64,
}

impl Default for SoftArmConfig {
    /// A silicone arm of 0.6 m in 3 sections of 8 segments, markers every
    /// 4 segments (7 keypoints).
    fn default() -> Self {
        Self {
            sections: 3,
            segments_per_section: 8,
            length_m: 0.6,
            mount_height_m: 1.0,
            radius_m: [0.02, 0.011],
            density_kg_m3: 1100.0,
            bending_stiffness_nm2: vec![0.09, 0.05, 0.025],
            damping_nms: 1.0,
            hinge_limit_rad: 0.5,
            tendon_offset_m: 0.012,
            tendon_friction_n: 0.8,
            tendon_backlash_m: 0.0015,
            pretension_m: 0.001,
            drive_stiffness_n_m: 3000.0,
            max_tension_n: 80.0,
            drive_time_constant_secs: 0.04,
            gravity: true,
            actuated: true,
            marker_every: 4,
            timestep_secs: 0.002,
        }
    }
}

impl SoftArmConfig {
    /// The bare beam the cantilever validation loads: no gravity, no
    /// tendons, bending stiffness `ei_nm2` throughout, a tube of 15 mm
    /// radius, `segments_per_section` segments in each of the 3 sections.
    pub fn bare_beam(ei_nm2: f64, segments_per_section: usize) -> Self {
        Self {
            gravity: false,
            actuated: false,
            bending_stiffness_nm2: vec![ei_nm2; 3],
            segments_per_section,
            radius_m: [0.015, 0.015],
            ..Self::default()
        }
    }

    /// Segments in all.
    pub fn n_segments(&self) -> usize {
        self.sections * self.segments_per_section
    }

    /// Length of one segment, m.
    pub fn segment_length_m(&self) -> f64 {
        self.length_m / self.n_segments() as f64
    }

    /// Markers (keypoints): the mount's, one every `marker_every`
    /// segments, and the tip's.
    pub fn n_markers(&self) -> usize {
        self.n_segments() / self.marker_every + 1
    }

    /// The hinge stiffness of segment `i`, N m/rad.
    pub fn hinge_stiffness_nm(&self, i: usize) -> f64 {
        self.bending_stiffness_nm2[i / self.segments_per_section] / self.segment_length_m()
    }

    /// The tube's radius along it, at fraction `s` in 0..=1 from the mount.
    pub fn radius_at(&self, s: f64) -> f64 {
        self.radius_m[0] + (self.radius_m[1] - self.radius_m[0]) * s.clamp(0.0, 1.0)
    }

    /// Checks every value.
    ///
    /// # Errors
    /// [`SoftArmError::InvalidConfig`] naming the value out of range.
    pub fn validate(&self) -> Result<(), SoftArmError> {
        let bad = |m: String| Err(SoftArmError::InvalidConfig(m));
        if !(1..=8).contains(&self.sections) {
            return bad(format!("sections = {} must lie in 1..=8", self.sections));
        }
        if !(1..=64).contains(&self.segments_per_section) {
            return bad(format!(
                "segments_per_section = {} must lie in 1..=64",
                self.segments_per_section
            ));
        }
        if self.marker_every == 0 || !self.n_segments().is_multiple_of(self.marker_every) {
            return bad(format!(
                "marker_every = {} must divide the {} segments",
                self.marker_every,
                self.n_segments()
            ));
        }
        if self.n_markers() < 2 {
            return bad("the arm needs at least two markers".into());
        }
        if self.bending_stiffness_nm2.len() != self.sections {
            return bad(format!(
                "{} bending stiffnesses for {} sections",
                self.bending_stiffness_nm2.len(),
                self.sections
            ));
        }
        let positive = [
            ("length_m", self.length_m),
            ("mount_height_m", self.mount_height_m),
            ("radius_m[0]", self.radius_m[0]),
            ("radius_m[1]", self.radius_m[1]),
            ("density_kg_m3", self.density_kg_m3),
            ("damping_nms", self.damping_nms),
            ("hinge_limit_rad", self.hinge_limit_rad),
            ("tendon_offset_m", self.tendon_offset_m),
            ("drive_stiffness_n_m", self.drive_stiffness_n_m),
            ("max_tension_n", self.max_tension_n),
            ("drive_time_constant_secs", self.drive_time_constant_secs),
            ("timestep_secs", self.timestep_secs),
        ];
        for (name, v) in positive.into_iter().chain(
            self.bending_stiffness_nm2
                .iter()
                .map(|&v| ("bending_stiffness_nm2", v)),
        ) {
            if !(v.is_finite() && v > 0.0) {
                return bad(format!("{name} = {v} must be finite and positive"));
            }
        }
        for (name, v) in [
            ("tendon_friction_n", self.tendon_friction_n),
            ("tendon_backlash_m", self.tendon_backlash_m),
            ("pretension_m", self.pretension_m),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return bad(format!("{name} = {v} must be finite and not negative"));
            }
        }
        if self.timestep_secs > 0.01 {
            return bad(format!(
                "timestep_secs = {} is too coarse for the chain (at most 0.01)",
                self.timestep_secs
            ));
        }
        if self.tendon_offset_m >= self.radius_m[0].min(self.radius_m[1]) * 1.5 {
            return bad(format!(
                "tendon_offset_m = {} lies outside the tube",
                self.tendon_offset_m
            ));
        }
        Ok(())
    }
}

/// The name of segment `i`'s body.
pub(super) fn segment_body(i: usize) -> String {
    format!("seg{i}")
}

/// The name of marker `k`'s site.
pub(super) fn marker_site(k: usize) -> String {
    format!("marker{k}")
}

/// The names of section `s`'s two tendons' drives: (bends towards -x,
/// bends towards +x).
pub(super) fn drive_names(s: usize) -> [String; 2] {
    [format!("drive{s}_minus"), format!("drive{s}_plus")]
}

/// The MuJoCo model of `cfg` (MJCF). `cfg` must be valid.
pub fn mjcf(cfg: &SoftArmConfig) -> String {
    use std::fmt::Write;
    let n = cfg.n_segments();
    let l = cfg.segment_length_m();
    let o = cfg.tendon_offset_m;
    let mut x = String::new();
    let gravity = if cfg.gravity { "0 0 -9.81" } else { "0 0 0" };
    let _ = writeln!(
        x,
        r#"<mujoco model="softarm">
  <compiler angle="radian"/>
  <option timestep="{ts}" gravity="{gravity}" integrator="implicitfast"/>
  <default>
    <geom type="capsule" contype="0" conaffinity="0" density="{rho}"/>
    <site size="0.003"/>
  </default>
  <worldbody>
    <body name="mount" pos="0 0 {h}">
      <geom type="cylinder" fromto="0 0 0.03 0 0 0" size="{rm}" density="0"/>
      <geom fromto="0 0 0 0 0 {half}" size="{r0}"/>
      <site name="{m0}" pos="0 0 0"/>
      <site name="anchor_minus" pos="{mo} 0 0"/>
      <site name="anchor_plus" pos="{o} 0 0"/>"#,
        ts = cfg.timestep_secs,
        rho = cfg.density_kg_m3,
        h = cfg.mount_height_m,
        rm = cfg.radius_m[0] * 1.6,
        half = -l / 2.0,
        r0 = cfg.radius_at(0.0),
        m0 = marker_site(0),
        mo = -o,
    );
    for i in 0..n {
        let indent = "  ".repeat(i + 3);
        // The first hinge half a segment below the mount, the rest one
        // segment apart; the last segment reaches half a segment past its
        // hinge, to the tip.
        let z = if i == 0 { -l / 2.0 } else { -l };
        let reach = if i + 1 == n { l / 2.0 } else { l };
        let s_mid = ((i as f64 + 0.5) * l + reach / 2.0) / cfg.length_m;
        let _ = writeln!(
            x,
            r#"{indent}<body name="{b}" pos="0 0 {z}">
{indent}  <joint name="hinge{i}" type="hinge" axis="0 1 0" stiffness="{k}" damping="{d}" armature="0.0001" limited="true" range="{lo} {hi}"/>
{indent}  <geom fromto="0 0 0 0 0 {neg_reach}" size="{r}"/>
{indent}  <site name="s{i}_minus" pos="{mo} 0 {mid}"/>
{indent}  <site name="s{i}_plus" pos="{o} 0 {mid}"/>"#,
            b = segment_body(i),
            k = cfg.hinge_stiffness_nm(i),
            d = cfg.damping_nms,
            lo = -cfg.hinge_limit_rad,
            hi = cfg.hinge_limit_rad,
            neg_reach = -reach,
            r = cfg.radius_at(s_mid),
            mo = -o,
            mid = -reach / 2.0,
        );
        // A marker at the end of every `marker_every`-th segment: at the
        // lumped beam's stations, whole segments from the mount.
        let station = i + 1;
        if station.is_multiple_of(cfg.marker_every) {
            let _ = writeln!(
                x,
                r#"{indent}  <site name="{m}" pos="0 0 {half}"/>"#,
                m = marker_site(station / cfg.marker_every),
                half = -l / 2.0,
            );
        }
    }
    for i in (0..n).rev() {
        let _ = writeln!(x, "{}</body>", "  ".repeat(i + 3));
    }
    x.push_str("    </body>\n  </worldbody>\n");
    if cfg.actuated {
        x.push_str("  <tendon>\n");
        for s in 0..cfg.sections {
            let end = (s + 1) * cfg.segments_per_section;
            for side in ["minus", "plus"] {
                let _ = writeln!(
                    x,
                    r#"    <spatial name="tendon{s}_{side}" frictionloss="{f}" solreffriction="{tc} 1" width="0.001">
      <site site="anchor_{side}"/>"#,
                    f = cfg.tendon_friction_n,
                    // As stiff as the step allows: MuJoCo's dry friction
                    // is a soft constraint that creeps under a steady pull.
                    tc = 2.0 * cfg.timestep_secs,
                );
                for i in 0..end {
                    let _ = writeln!(x, r#"      <site site="s{i}_{side}"/>"#);
                }
                x.push_str("    </spatial>\n");
            }
        }
        x.push_str("  </tendon>\n  <actuator>\n");
        for s in 0..cfg.sections {
            for (side, name) in ["minus", "plus"].into_iter().zip(drive_names(s)) {
                let _ = writeln!(
                    x,
                    r#"    <position name="{name}" tendon="tendon{s}_{side}" kp="{kp}" timeconst="{tc}" forcelimited="true" forcerange="{fmin} 0" ctrllimited="false"/>"#,
                    kp = cfg.drive_stiffness_n_m,
                    tc = cfg.drive_time_constant_secs,
                    fmin = -cfg.max_tension_n,
                );
            }
        }
        x.push_str("  </actuator>\n");
    }
    x.push_str("</mujoco>\n");
    x
}
