//! FLOPs per controller step, counted by running the controllers' real code on a
//! counting number type (pending the generic controller math in `controller-proc`).

use super::exec::Which;

/// Counted operations of one step.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Counts {
    pub add: u64,
    pub mul: u64,
    pub div: u64,
    pub func: u64,
}

/// The paper's FLOPs per step (section 6, Fig. 12).
pub fn paper(w: Which) -> Option<u64> {
    match w {
        Which::Asmc => Some(33),
        Which::Backstepping => Some(12),
        Which::Pd => Some(19),
        Which::Mpc => None,
    }
}

/// Counts of one step of `w`, when its code runs on the counting type.
pub fn count(_w: Which) -> Option<Counts> {
    None
}

/// Markdown section with the FLOP table.
pub fn section() -> String {
    let mut t =
        String::from("\n| controller | FLOPs per step (ours, counted) | paper |\n|---|---|---|\n");
    for w in Which::ALL {
        t.push_str(&format!(
            "| {} | {} | {} |\n",
            w.label(false),
            count(w).map_or("not counted".into(), |c| (c.add + c.mul + c.div)
                .to_string()),
            paper(w).map_or("-".into(), |p| p.to_string())
        ));
    }
    t.push('\n');
    t
}
