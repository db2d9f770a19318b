//! Work said before it starts: every command that simulates estimates its CPU time,
//! prints the estimate when it exceeds a minute and refuses a budget of 24 h of one core
//! unless `--no-budget` is given.

use super::super::Failure;

/// Work above which a command refuses to start without `--no-budget`: 24 h of one core.
pub(crate) const BUDGET_CPU_S: f64 = 24.0 * 3600.0;

/// Say the work before it starts when it is estimated above a minute of CPU, and refuse
/// it above [`BUDGET_CPU_S`] unless `no_budget`; `what` says what is estimated.
pub(crate) fn announce_work(no_budget: bool, cpu_s: f64, what: &str) -> Result<(), Failure> {
    check_work(no_budget, cpu_s, what).map_err(Failure::bad)
}

/// [`announce_work`] for library hooks: the refusal as its one-line message.
pub(crate) fn check_work(no_budget: bool, cpu_s: f64, what: &str) -> Result<(), String> {
    let human = |s: f64| {
        if s < 3600.0 {
            format!("{:.0} min", s / 60.0)
        } else {
            format!("{:.1} h", s / 3600.0)
        }
    };
    if cpu_s > BUDGET_CPU_S && !no_budget {
        return Err(format!(
            "the work is estimated at {} of one core ({what}), beyond the budget of 24 h: shorten it, or pass --no-budget",
            human(cpu_s)
        ));
    }
    if cpu_s > 60.0 {
        eprintln!("note: estimated {} of CPU ({what})", human(cpu_s));
    }
    Ok(())
}
