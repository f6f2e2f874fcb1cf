//! The registry of ported MetaWorld tasks.

use super::sawyer::{SawyerEnv, SawyerTask, TaskDef};
use crate::error::{Result, SimError};

#[path = "basketball.rs"]
mod basketball;
#[path = "bin_picking.rs"]
mod bin_picking;
#[path = "box_close.rs"]
mod box_close;
#[path = "button_press.rs"]
mod button_press;
#[path = "button_press_topdown.rs"]
mod button_press_topdown;
#[path = "coffee.rs"]
mod coffee;
#[path = "coffee_button.rs"]
mod coffee_button;
#[path = "dial_turn.rs"]
mod dial_turn;
#[path = "door_close.rs"]
mod door_close;
#[path = "door_lock.rs"]
mod door_lock;
#[path = "door_open.rs"]
mod door_open;
#[path = "drawer_close.rs"]
mod drawer_close;
#[path = "drawer_open.rs"]
mod drawer_open;
#[path = "faucet.rs"]
mod faucet;
#[path = "hammer.rs"]
mod hammer;
#[path = "hand_insert.rs"]
mod hand_insert;
#[path = "handle.rs"]
mod handle;
#[path = "lever_pull.rs"]
mod lever_pull;
#[path = "nut.rs"]
mod nut;
#[path = "peg_insert_side.rs"]
mod peg_insert_side;
#[path = "peg_unplug_side.rs"]
mod peg_unplug_side;
#[path = "pick_out_of_hole.rs"]
mod pick_out_of_hole;
#[path = "pick_place.rs"]
mod pick_place;
#[path = "plate_slide.rs"]
mod plate_slide;
#[path = "push.rs"]
mod push;
#[path = "push_back.rs"]
mod push_back;
#[path = "push_wall.rs"]
mod push_wall;
#[path = "reach.rs"]
mod reach;
#[path = "shelf_place.rs"]
mod shelf_place;
#[path = "soccer.rs"]
mod soccer;
#[path = "stick.rs"]
mod stick;
#[path = "sweep.rs"]
mod sweep;
#[path = "sweep_into.rs"]
mod sweep_into;
#[path = "window_close.rs"]
mod window_close;
#[path = "window_open.rs"]
mod window_open;

/// Every ported task's constants: MT10 in its order, then the other MT50 tasks.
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
    reach::WALL,
    push_wall::DEF,
    pick_place::WALL,
    button_press::PRESS,
    button_press::WALL,
    button_press::TOPDOWN_WALL,
    door_close::DEF,
    handle::PRESS,
    handle::PRESS_SIDE,
    handle::PULL,
    handle::PULL_SIDE,
    plate_slide::SLIDE,
    plate_slide::SIDE,
    plate_slide::BACK,
    plate_slide::BACK_SIDE,
    faucet::OPEN,
    faucet::CLOSE,
    coffee_button::DEF,
    lever_pull::DEF,
    dial_turn::DEF,
    push_back::DEF,
    sweep::DEF,
    sweep_into::DEF,
    soccer::DEF,
    door_lock::LOCK,
    door_lock::UNLOCK,
    hand_insert::DEF,
    coffee::PUSH,
    coffee::PULL,
    pick_out_of_hole::DEF,
    shelf_place::DEF,
    hammer::DEF,
    box_close::DEF,
    peg_unplug_side::DEF,
    bin_picking::DEF,
    stick::PUSH,
    stick::PULL,
    nut::ASSEMBLY,
    nut::DISASSEMBLE,
    basketball::DEF,
];

impl SawyerEnv {
    /// The MetaWorld task `name` (e.g. `reach-v3`) in its scene.
    pub fn new(name: &str) -> Result<Self> {
        Self::with_task(build(name)?)
    }
}

/// A task by its MetaWorld name (`reach-v3`).
pub fn build(name: &str) -> Result<Box<dyn SawyerTask>> {
    Ok(match name {
        "reach-v3" => Box::new(reach::Reach::plain()),
        "push-v3" => Box::new(push::Push),
        "pick-place-v3" => Box::new(pick_place::PickPlace::plain()),
        "door-open-v3" => Box::new(door_open::DoorOpen),
        "drawer-open-v3" => Box::new(drawer_open::DrawerOpen),
        "drawer-close-v3" => Box::new(drawer_close::DrawerClose),
        "button-press-topdown-v3" => Box::new(button_press_topdown::ButtonPressTopdown),
        "peg-insert-side-v3" => Box::new(peg_insert_side::PegInsertSide),
        "window-open-v3" => Box::new(window_open::WindowOpen),
        "window-close-v3" => Box::new(window_close::WindowClose),
        "reach-wall-v3" => Box::new(reach::Reach::wall()),
        "push-wall-v3" => Box::new(push_wall::PushWall),
        "pick-place-wall-v3" => Box::new(pick_place::PickPlace::wall()),
        "button-press-v3" => Box::new(button_press::ButtonPress::press()),
        "button-press-wall-v3" => Box::new(button_press::ButtonPress::wall()),
        "button-press-topdown-wall-v3" => Box::new(button_press::ButtonPress::topdown_wall()),
        "door-close-v3" => Box::new(door_close::DoorClose),
        "handle-press-v3" => Box::new(handle::Handle::press()),
        "handle-press-side-v3" => Box::new(handle::Handle::press_side()),
        "handle-pull-v3" => Box::new(handle::Handle::pull()),
        "handle-pull-side-v3" => Box::new(handle::Handle::pull_side()),
        "plate-slide-v3" => Box::new(plate_slide::PlateSlide::slide()),
        "plate-slide-side-v3" => Box::new(plate_slide::PlateSlide::side()),
        "plate-slide-back-v3" => Box::new(plate_slide::PlateSlide::back()),
        "plate-slide-back-side-v3" => Box::new(plate_slide::PlateSlide::back_side()),
        "faucet-open-v3" => Box::new(faucet::Faucet::open()),
        "faucet-close-v3" => Box::new(faucet::Faucet::close()),
        "coffee-button-v3" => Box::new(coffee_button::CoffeeButton),
        "lever-pull-v3" => Box::new(lever_pull::LeverPull),
        "dial-turn-v3" => Box::new(dial_turn::DialTurn),
        "push-back-v3" => Box::new(push_back::PushBack),
        "sweep-v3" => Box::new(sweep::Sweep),
        "sweep-into-v3" => Box::new(sweep_into::SweepInto),
        "soccer-v3" => Box::new(soccer::Soccer),
        "door-lock-v3" => Box::new(door_lock::DoorLock::lock()),
        "door-unlock-v3" => Box::new(door_lock::DoorLock::unlock()),
        "hand-insert-v3" => Box::new(hand_insert::HandInsert),
        "coffee-push-v3" => Box::new(coffee::Coffee::push()),
        "coffee-pull-v3" => Box::new(coffee::Coffee::pull()),
        "pick-out-of-hole-v3" => Box::new(pick_out_of_hole::PickOutOfHole),
        "shelf-place-v3" => Box::new(shelf_place::ShelfPlace),
        "hammer-v3" => Box::new(hammer::Hammer),
        "box-close-v3" => Box::new(box_close::BoxClose),
        "peg-unplug-side-v3" => Box::new(peg_unplug_side::PegUnplugSide),
        "bin-picking-v3" => Box::new(bin_picking::BinPicking),
        "stick-push-v3" => Box::new(stick::Stick::push()),
        "stick-pull-v3" => Box::new(stick::Stick::pull()),
        "assembly-v3" => Box::new(nut::Nut::assembly()),
        "disassemble-v3" => Box::new(nut::Nut::disassemble()),
        "basketball-v3" => Box::new(basketball::Basketball),
        _ => {
            return Err(SimError::UnknownTask { name: name.to_string(), known: TASKS.iter().map(|t| t.name).collect::<Vec<_>>().join(", ") });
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
