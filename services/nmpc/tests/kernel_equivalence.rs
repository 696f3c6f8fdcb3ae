//! The solver's stage kernels (`forward_rollout`, `stage_backward`, `stage_first_hu`:
//! docs/nmpc.md §7) change the arithmetic, not the controller: a closed loop run with them
//! stays within rounding-amplified distance of the same loop run on the reference methods
//! (`dynamics`, `hx_hu`, `hu`, the solver's default Euler step and costate recursion), for the
//! nominal and the PC problem, cooperative and uncooperative.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::needless_range_loop)]

mod common;

use common::{FullSeedModel, cfg, section_2_4_signals, solver_config};
use rig_cgmres::{Cgmres, OcpProblem};
use rig_config::RigConfig;
use rig_nmpc::{ImpedanceProblem, NU};

/// The problem through its plain methods only: every stage method is the trait's default.
#[derive(Debug, Clone)]
struct Reference<const Q: usize, const NX: usize>(ImpedanceProblem<Q, NX>);

impl<const Q: usize, const NX: usize> OcpProblem<NX, NU> for Reference<Q, NX> {
    type StageMemo = ();

    fn dynamics(&self, t: f64, x: &[f64; NX], u: &[f64; NU], dx: &mut [f64; NX]) {
        self.0.dynamics(t, x, u, dx);
    }
    fn hx(&self, t: f64, x: &[f64; NX], u: &[f64; NU], l: &[f64; NX], hx: &mut [f64; NX]) {
        self.0.hx(t, x, u, l, hx);
    }
    fn hu(&self, t: f64, x: &[f64; NX], u: &[f64; NU], l: &[f64; NX], hu: &mut [f64; NU]) {
        self.0.hu(t, x, u, l, hu);
    }
    fn hx_hu(
        &self,
        t: f64,
        x: &[f64; NX],
        u: &[f64; NU],
        l: &[f64; NX],
        hx: &mut [f64; NX],
        hu: &mut [f64; NU],
    ) {
        self.0.hx_hu(t, x, u, l, hx, hu);
    }
    fn terminal_gradient(&self, t: f64, x: &[f64; NX], phix: &mut [f64; NX]) {
        self.0.terminal_gradient(t, x, phix);
    }
}

/// What a closed loop needs of either solver.
trait Loop<const Q: usize, const NX: usize> {
    fn problem_mut(&mut self) -> &mut ImpedanceProblem<Q, NX>;
    fn problem(&self) -> &ImpedanceProblem<Q, NX>;
    fn init(&mut self, t: f64, x: &[f64; NX]);
    fn control(&self) -> [f64; NU];
    fn update(&mut self, t: f64, x: &[f64; NX], xdot: &[f64; NX], dt: f64) -> f64;
}

/// The impedance problem inside either solver's problem type.
trait AsImpedance<const Q: usize, const NX: usize> {
    fn impedance(&self) -> &ImpedanceProblem<Q, NX>;
    fn impedance_mut(&mut self) -> &mut ImpedanceProblem<Q, NX>;
}

impl<const Q: usize, const NX: usize> AsImpedance<Q, NX> for ImpedanceProblem<Q, NX> {
    fn impedance(&self) -> &ImpedanceProblem<Q, NX> {
        self
    }
    fn impedance_mut(&mut self) -> &mut ImpedanceProblem<Q, NX> {
        self
    }
}

impl<const Q: usize, const NX: usize> AsImpedance<Q, NX> for Reference<Q, NX> {
    fn impedance(&self) -> &ImpedanceProblem<Q, NX> {
        &self.0
    }
    fn impedance_mut(&mut self) -> &mut ImpedanceProblem<Q, NX> {
        &mut self.0
    }
}

impl<P, const Q: usize, const NX: usize> Loop<Q, NX> for Cgmres<P, NX, NU>
where
    P: OcpProblem<NX, NU> + AsImpedance<Q, NX>,
{
    fn problem_mut(&mut self) -> &mut ImpedanceProblem<Q, NX> {
        Cgmres::problem_mut(self).impedance_mut()
    }
    fn problem(&self) -> &ImpedanceProblem<Q, NX> {
        Cgmres::problem(self).impedance()
    }
    fn init(&mut self, t: f64, x: &[f64; NX]) {
        Cgmres::init(self, t, x).unwrap();
    }
    fn control(&self) -> [f64; NU] {
        *Cgmres::control(self)
    }
    fn update(&mut self, t: f64, x: &[f64; NX], xdot: &[f64; NX], dt: f64) -> f64 {
        self.update_with_state_derivative(t, x, xdot, dt)
            .unwrap()
            .kkt_norm
    }
}

/// §2.4's scenario against the seed's full model; returns Z_A after every update.
fn run<const Q: usize, const NX: usize>(
    c: &RigConfig,
    s: &mut impl Loop<Q, NX>,
    cooperative: bool,
    secs: f64,
) -> Vec<[f64; 2]> {
    let ts = c.nmpc.sample_time_s;
    let (z_h, sigma) = common::driver_mean_sigma(c);
    let sig = section_2_4_signals(c, cooperative);
    let plant = FullSeedModel::from_config(c);
    let z0 = [
        c.automation.initial_damping_nms_per_rad,
        c.automation.initial_stiffness_nm_per_rad,
    ];
    let mut x = [0.0, 0.0, 0.0, 0.0, z0[0], z0[1]];
    let mut out = vec![];
    let steps = (secs / ts).round() as usize;
    for k in 0..steps {
        let t = k as f64 * ts;
        let p = s.problem_mut();
        p.set_intents_with(t, |tt| {
            let v = sig(tt);
            [v.theta_h, v.theta_a, 0.0]
        })
        .unwrap();
        p.set_driver_impedance(t, z_h, sigma, None).unwrap();
        let meas = common::measurement(&x);
        let xs = s.problem().state_from(&meas).unwrap();
        if k == 0 {
            s.init(t, &xs);
        }
        let u0 = s.control();
        let xdot = s.problem().state_derivative(t, &xs, &u0);
        let kkt = s.update(t, &xs, &xdot, ts);
        assert!(kkt.is_finite());
        let gamma = s.problem().input_of(meas.z_a, &u0);
        plant.advance(&mut x, t, ts, 20, gamma, &sig);
        out.push([x[4], x[5]]);
    }
    out
}

fn compare<const Q: usize, const NX: usize>(preset: &str, cooperative: bool) -> f64 {
    let c = cfg(preset);
    let p = ImpedanceProblem::<Q, NX>::from_config(&c).unwrap();
    let guess = p.stage_guess([
        c.automation.initial_damping_nms_per_rad,
        c.automation.initial_stiffness_nm_per_rad,
    ]);
    let mut fast = Cgmres::new(p.clone(), solver_config(&c)).unwrap();
    fast.set_stage_guess(&guess);
    let mut reference = Cgmres::new(Reference(p), solver_config(&c)).unwrap();
    reference.set_stage_guess(&guess);
    let secs = 12.0;
    let a = run(&c, &mut fast, cooperative, secs);
    let b = run(&c, &mut reference, cooperative, secs);
    let mut worst = 0.0f64;
    for (za, zb) in a.iter().zip(&b) {
        for i in 0..2 {
            worst = worst.max((za[i] - zb[i]).abs());
        }
    }
    eprintln!("{preset} Q={Q} cooperative={cooperative}: max |ΔZ_A| = {worst:.3e}");
    worst
}

#[test]
fn kernels_track_the_reference_solver_in_closed_loop() {
    for preset in ["seed-ch2-active-safety", "seed-ch2-assistive"] {
        for cooperative in [true, false] {
            assert!(compare::<1, 4>(preset, cooperative) < 1e-9);
            assert!(compare::<9, 20>(preset, cooperative) < 1e-9);
        }
    }
}
