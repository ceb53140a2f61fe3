// Throwaway: N RK4 steps of a scenario's closed loop, for callgrind instruction counts.
use gpebo::integrators::{Integrator, Rk4, StepStats};
use gpebo::simulation::system::ClosedLoop;
use gpebo::simulation::{Scenario, ScenarioFile};
use std::path::Path;
fn main() {
    let a: Vec<String> = std::env::args().collect();
    let (path, dt, n): (&str, f64, usize) = (&a[1], a[2].parse().unwrap(), a[3].parse().unwrap());
    let sc = Scenario::resolve(ScenarioFile::read(Path::new(path)).unwrap()).unwrap();
    let mut sys = ClosedLoop::new(&sc);
    let mut s = sys.initial_state(&sc);
    let mut rk = Rk4::with_dim(dt, s.len()).unwrap();
    let mut st = StepStats::default();
    rk.advance(&mut sys, 0.0, &mut s, n as f64 * dt, &mut st)
        .unwrap();
    println!("{} {:?}", st.steps, &s[..2]);
}
