//! The registry of ported MetaWorld tasks.

use super::sawyer::{SawyerTask, TaskDef};
use crate::error::{Result, SimError};

#[path = "button_press_topdown.rs"]
mod button_press_topdown;
#[path = "door_open.rs"]
mod door_open;
#[path = "drawer_close.rs"]
mod drawer_close;
#[path = "drawer_open.rs"]
mod drawer_open;
#[path = "peg_insert_side.rs"]
mod peg_insert_side;
#[path = "pick_place.rs"]
mod pick_place;
#[path = "push.rs"]
mod push;
#[path = "reach.rs"]
mod reach;
#[path = "window_close.rs"]
mod window_close;
#[path = "window_open.rs"]
mod window_open;

/// Every ported task's constants, in MT10 order.
pub static TASKS: &[TaskDef] = &[
    reach::DEF,
    push::DEF,
    pick_place::DEF,
    door_open::DEF,
    drawer_open::DEF,
    drawer_close::DEF,
    button_press_topdown::DEF,
    peg_insert_side::DEF,
    window_open::DEF,
    window_close::DEF,
];

/// A task by its MetaWorld name (`reach-v3`).
pub fn build(name: &str) -> Result<Box<dyn SawyerTask>> {
    Ok(match name {
        "reach-v3" => Box::new(reach::Reach::default()),
        "push-v3" => Box::new(push::Push::default()),
        "pick-place-v3" => Box::new(pick_place::PickPlace::default()),
        "door-open-v3" => Box::new(door_open::DoorOpen::default()),
        "drawer-open-v3" => Box::new(drawer_open::DrawerOpen::default()),
        "drawer-close-v3" => Box::new(drawer_close::DrawerClose::default()),
        "button-press-topdown-v3" => Box::new(button_press_topdown::ButtonPressTopdown::default()),
        "peg-insert-side-v3" => Box::new(peg_insert_side::PegInsertSide::default()),
        "window-open-v3" => Box::new(window_open::WindowOpen::default()),
        "window-close-v3" => Box::new(window_close::WindowClose::default()),
        _ => {
            return Err(SimError::UnknownTask {
                name: name.to_string(),
                known: TASKS.iter().map(|t| t.name).collect::<Vec<_>>().join(", "),
            });
        }
    })
}

/// Euclidean norm of `a - b`.
pub(crate) fn dist(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum::<f64>().sqrt()
}

/// The three-position helper most tasks share: `[x, y, z]` from a slice.
pub(crate) fn xyz(v: &[f64]) -> [f64; 3] {
    [v[0], v[1], v[2]]
}
