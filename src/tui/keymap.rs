//! The one key map: every key of the workbench, the [`Action`] it asks for and the line
//! the help overlay shows for it. Key handling and the help read the same table, so a key
//! cannot be handled without being listed or listed without being handled.

use crossterm::event::KeyCode;

/// Everything a key can ask for in the normal mode (the filter and the help overlay take
/// keys of their own, see [`FILTER_HELP`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Action {
    Quit,
    Up,
    Down,
    StartFilter,
    /// A method key 1..=8.
    Method(u8),
    /// Step the level N or samples K up (`true`) or down.
    Param(bool),
    ToggleShadows,
    ToggleReflections,
    ToggleTerminator,
    ToggleGround,
    /// Samples per pixel: 1, 4, 16.
    CycleSpp,
    /// Smooth by angle: off, 30, 60 degrees.
    CycleSmoothAngle,
    /// Orbit by this many degrees of yaw.
    Orbit(f32),
    /// Tilt by this many degrees of pitch.
    Tilt(f32),
    /// Multiply the zoom.
    Zoom(f32),
    ResetCamera,
    Cancel,
    MarkA,
    Flip,
    Diff,
    Export,
    Experiment,
    Help,
}

/// Degrees per orbit or tilt key press.
pub const ORBIT_STEP_DEG: f32 = 15.0;
/// Zoom factor per `[` / `]` press.
pub const ZOOM_STEP: f32 = 1.25;

/// Keys, the help's spelling of them, what they do, and the action of the key pressed.
pub struct Binding {
    pub keys: &'static [KeyCode],
    pub label: &'static str,
    pub help: &'static str,
    pub action: fn(KeyCode) -> Action,
}

const fn ch(c: char) -> KeyCode {
    KeyCode::Char(c)
}

/// The method key pressed, 1..=8.
fn method_key(code: KeyCode) -> Action {
    match code {
        KeyCode::Char(c @ '1'..='9') => Action::Method(c as u8 - b'0'),
        _ => Action::Method(1),
    }
}

/// Every key of the normal mode, in the order the help lists them.
pub const KEYMAP: &[Binding] = &[
    Binding {
        keys: &[ch('j'), KeyCode::Down, ch('k'), KeyCode::Up],
        label: "j/k, Down/Up",
        help: "select mesh",
        action: |c| match c {
            KeyCode::Char('j') | KeyCode::Down => Action::Down,
            _ => Action::Up,
        },
    },
    Binding {
        keys: &[ch('/')],
        label: "/",
        help: "filter meshes by name (Enter keeps, Esc clears)",
        action: |_| Action::StartFilter,
    },
    Binding {
        keys: &[ch('1'), ch('2'), ch('3'), ch('4')],
        label: "1 2 3 4",
        help: "flat, simple:N, catmull-clark:N, lagrange-curve:K",
        action: method_key,
    },
    Binding {
        keys: &[ch('5'), ch('6'), ch('7'), ch('8')],
        label: "5 6 7 8",
        help: "phong, lagrange-quadratic, loop:N, lagrange-surface",
        action: method_key,
    },
    Binding {
        keys: &[ch('+'), ch('='), ch('-'), ch('_')],
        label: "+/-",
        help: "level N or samples K of the method",
        action: |c| Action::Param(matches!(c, KeyCode::Char('+' | '='))),
    },
    Binding {
        keys: &[ch('s'), ch('r'), ch('t'), ch('g')],
        label: "s r t g",
        help: "toggle shadows, reflections, terminator fix, ground",
        action: |c| match c {
            KeyCode::Char('s') => Action::ToggleShadows,
            KeyCode::Char('r') => Action::ToggleReflections,
            KeyCode::Char('t') => Action::ToggleTerminator,
            _ => Action::ToggleGround,
        },
    },
    Binding {
        keys: &[ch('a')],
        label: "a",
        help: "anti-aliasing: 1, 4 or 16 samples per pixel",
        action: |_| Action::CycleSpp,
    },
    Binding {
        keys: &[ch('n')],
        label: "n",
        help: "smooth by angle: off, 30 or 60 degrees (creases)",
        action: |_| Action::CycleSmoothAngle,
    },
    Binding {
        keys: &[ch('h'), KeyCode::Left, ch('l'), KeyCode::Right],
        label: "h/l, Left/Right",
        help: "orbit the camera left/right",
        action: |c| match c {
            KeyCode::Char('h') | KeyCode::Left => Action::Orbit(-ORBIT_STEP_DEG),
            _ => Action::Orbit(ORBIT_STEP_DEG),
        },
    },
    Binding {
        keys: &[ch('J'), ch('K')],
        label: "J/K",
        help: "tilt the camera down/up",
        action: |c| match c {
            KeyCode::Char('J') => Action::Tilt(-ORBIT_STEP_DEG),
            _ => Action::Tilt(ORBIT_STEP_DEG),
        },
    },
    Binding {
        keys: &[ch('['), ch(']')],
        label: "[ ]",
        help: "zoom out / in",
        action: |c| match c {
            KeyCode::Char('[') => Action::Zoom(1.0 / ZOOM_STEP),
            _ => Action::Zoom(ZOOM_STEP),
        },
    },
    Binding {
        keys: &[ch('0')],
        label: "0",
        help: "reset the camera",
        action: |_| Action::ResetCamera,
    },
    Binding {
        keys: &[KeyCode::Esc],
        label: "Esc",
        help: "cancel the render, else the experiment",
        action: |_| Action::Cancel,
    },
    Binding {
        keys: &[ch('c')],
        label: "c",
        help: "mark the current render as A",
        action: |_| Action::MarkA,
    },
    Binding {
        keys: &[KeyCode::Tab],
        label: "Tab",
        help: "flip between A and the current render B",
        action: |_| Action::Flip,
    },
    Binding {
        keys: &[ch('d')],
        label: "d",
        help: "difference heat map of A and B, RMSE/PSNR",
        action: |_| Action::Diff,
    },
    Binding {
        keys: &[ch('e')],
        label: "e",
        help: "export the table to CSV",
        action: |_| Action::Export,
    },
    Binding {
        keys: &[ch('E')],
        label: "E",
        help: "run the paper experiment in the background",
        action: |_| Action::Experiment,
    },
    Binding {
        keys: &[ch('?')],
        label: "?",
        help: "this help",
        action: |_| Action::Help,
    },
    Binding {
        keys: &[ch('q')],
        label: "q, Ctrl-C",
        help: "quit",
        action: |_| Action::Quit,
    },
];

/// The action of `code` in the normal mode.
pub fn action(code: KeyCode) -> Option<Action> {
    KEYMAP
        .iter()
        .find(|b| b.keys.contains(&code))
        .map(|b| (b.action)(code))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn no_key_is_bound_twice() {
        let keys: Vec<KeyCode> = KEYMAP.iter().flat_map(|b| b.keys.iter().copied()).collect();
        for (i, k) in keys.iter().enumerate() {
            assert!(!keys[..i].contains(k), "{k:?} is bound twice");
        }
    }

    #[test]
    fn the_help_fits_an_80x24_terminal() {
        assert!(KEYMAP.len() + 2 <= 24, "{} lines", KEYMAP.len());
    }

    #[test]
    fn every_listed_key_acts_and_its_label_names_it() {
        for b in KEYMAP {
            assert!(!b.keys.is_empty() && !b.help.is_empty(), "{}", b.label);
            for &k in b.keys {
                assert_eq!(action(k), Some((b.action)(k)));
                if let KeyCode::Char(c) = k {
                    // `=` and `_` are the unshifted `+` and `-`.
                    assert!(
                        b.label.contains(c) || "=_".contains(c),
                        "{c} missing from {}",
                        b.label
                    );
                }
            }
        }
        assert_eq!(action(ch('6')), Some(Action::Method(6)));
        assert_eq!(action(KeyCode::Up), Some(Action::Up));
        assert_eq!(action(ch('_')), Some(Action::Param(false)));
        assert_eq!(action(ch('g')), Some(Action::ToggleGround));
        assert_eq!(action(ch('K')), Some(Action::Tilt(ORBIT_STEP_DEG)));
        assert_eq!(action(KeyCode::Left), Some(Action::Orbit(-ORBIT_STEP_DEG)));
        assert_eq!(action(ch('a')), Some(Action::CycleSpp));
        assert_eq!(action(ch('n')), Some(Action::CycleSmoothAngle));
        assert_eq!(action(ch('x')), None);
    }
}
