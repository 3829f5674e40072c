//! The method panel: the method keys 1-8 with their level or samples, and the effect
//! switches of the scene. Owns its state and draws itself.

use ratatui::layout::Rect;
use ratatui::style::{Modifier, Style};
use ratatui::text::{Line, Span};
use ratatui::widgets::{Block, Paragraph};
use ratatui::Frame;

use crate::render::Spp;
use crate::smoothing::SmoothAngle;

/// The highest subdivision level `+` reaches: each level multiplies faces by four.
pub const MAX_LEVEL: u32 = 5;

/// The method keys 1-8 and their parameter (level N or samples K).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MethodChoice {
    /// 1..=8.
    pub key: u8,
    /// The parameter of each key's method (unused for flat, phong, quadratic).
    pub params: [u32; 8],
}

impl Default for MethodChoice {
    fn default() -> Self {
        MethodChoice {
            key: 1,
            params: [0, 1, 1, 16, 0, 0, 1, 0],
        }
    }
}

impl MethodChoice {
    /// The method string of the current choice, as the CLI spells it.
    pub fn method_string(&self) -> String {
        let p = self.params[self.key as usize - 1];
        match self.key {
            1 => "flat".into(),
            2 => format!("simple:{p}"),
            3 => format!("catmull-clark:{p}"),
            4 => format!("lagrange-curve:{p}"),
            5 => "phong".into(),
            6 => "lagrange-quadratic".into(),
            7 => format!("loop:{p}"),
            _ => "lagrange-surface".into(),
        }
    }

    /// Choose method key `key` (1..=8); false for a key without a method.
    pub fn select(&mut self, key: u8) -> bool {
        let ok = (1..=8).contains(&key);
        if ok {
            self.key = key;
        }
        ok
    }

    /// Step the parameter up (`up`) or down; false when the method has none.
    pub fn step(&mut self, up: bool) -> bool {
        let p = &mut self.params[self.key as usize - 1];
        match self.key {
            2 | 3 | 7 => {
                *p = if up {
                    (*p + 1).min(MAX_LEVEL)
                } else {
                    p.saturating_sub(1)
                };
                true
            }
            4 => {
                *p = if up {
                    (*p * 2).min(1024)
                } else {
                    (*p / 2).max(2)
                };
                true
            }
            _ => false,
        }
    }
}

/// The scene switches the keys `s`, `r`, `t` and `g` toggle.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Effects {
    pub shadows: bool,
    pub reflections: bool,
    pub shadow_terminator: bool,
    /// The slightly reflective ground plane under the mesh.
    pub ground: bool,
}

impl Default for Effects {
    fn default() -> Self {
        Effects {
            shadows: true,
            reflections: true,
            shadow_terminator: true,
            ground: true,
        }
    }
}

fn on_off(b: bool) -> &'static str {
    if b {
        "on"
    } else {
        "off"
    }
}

/// The samples per pixel `a` steps through.
pub const SPP_STEPS: [u32; 3] = [1, 4, 16];
/// The smooth angles `n` steps through, degrees (0: off, the paper's rule).
pub const SMOOTH_ANGLE_STEPS: [f32; 3] = [0.0, 30.0, 60.0];

/// The panel component.
#[derive(Debug, Clone, PartialEq)]
pub struct MethodPanel {
    pub choice: MethodChoice,
    pub effects: Effects,
    /// Samples per pixel of the full render (the coarse preview takes one).
    pub spp: Spp,
    /// Edges sharper than this are creases.
    pub smooth_angle: SmoothAngle,
}

impl Default for MethodPanel {
    fn default() -> Self {
        MethodPanel {
            choice: MethodChoice::default(),
            effects: Effects::default(),
            spp: Spp::ONE,
            smooth_angle: SmoothAngle::OFF,
        }
    }
}

/// The step after `now` in `steps`, round; the first when `now` is none of them.
fn next_step<T: PartialEq + Copy>(steps: &[T], now: T) -> T {
    let i = steps.iter().position(|&s| s == now).map_or(0, |i| i + 1);
    steps[i % steps.len()]
}

impl MethodPanel {
    /// The next samples per pixel: 1, 4, 16, then 1 again.
    pub fn cycle_spp(&mut self) {
        let n = next_step(&SPP_STEPS, self.spp.get());
        self.spp = Spp::new(n).expect("the steps lie in Spp's range");
    }

    /// The next smooth angle: off, 30, 60 degrees, then off again.
    pub fn cycle_smooth_angle(&mut self) {
        let d = next_step(&SMOOTH_ANGLE_STEPS, self.smooth_angle.get());
        self.smooth_angle = SmoothAngle::degrees(d).expect("the steps lie in 0..=180");
    }

    /// Draw the method, the switches and the zoom.
    pub fn draw(&self, f: &mut Frame, area: Rect, zoom: f32) {
        let fx = &self.effects;
        let lines = vec![
            Line::from(vec![
                Span::raw("method "),
                Span::styled(
                    format!("{} {}", self.choice.key, self.choice.method_string()),
                    Style::new().add_modifier(Modifier::BOLD),
                ),
            ]),
            Line::raw(format!(
                "shadows {}  reflections {}",
                on_off(fx.shadows),
                on_off(fx.reflections)
            )),
            Line::raw(format!(
                "terminator fix {}  ground {}",
                on_off(fx.shadow_terminator),
                on_off(fx.ground)
            )),
            Line::raw(format!(
                "spp {}  angle {}  zoom {zoom:.2}",
                self.spp.get(),
                if self.smooth_angle.is_off() {
                    "off".to_string()
                } else {
                    format!("{}°", self.smooth_angle)
                }
            )),
        ];
        f.render_widget(
            Paragraph::new(lines).block(Block::bordered().title(" Method ")),
            area,
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn samples_and_smooth_angles_cycle_through_their_steps() {
        let mut p = MethodPanel::default();
        let spp: Vec<u32> = (0..4)
            .map(|_| {
                p.cycle_spp();
                p.spp.get()
            })
            .collect();
        assert_eq!(spp, [4, 16, 1, 4]);
        let angles: Vec<f32> = (0..4)
            .map(|_| {
                p.cycle_smooth_angle();
                p.smooth_angle.get()
            })
            .collect();
        assert_eq!(angles, [30.0, 60.0, 0.0, 30.0]);
    }

    #[test]
    fn levels_and_samples_step_within_their_ranges_and_are_kept_per_method() {
        let mut m = MethodChoice::default();
        let strings: Vec<String> = (1..=8)
            .map(|k| {
                assert!(m.select(k));
                m.method_string()
            })
            .collect();
        assert_eq!(
            strings,
            [
                "flat",
                "simple:1",
                "catmull-clark:1",
                "lagrange-curve:16",
                "phong",
                "lagrange-quadratic",
                "loop:1",
                "lagrange-surface"
            ]
        );
        assert!(!m.select(9) && !m.select(0));
        m.select(3);
        for _ in 0..10 {
            m.step(true);
        }
        assert_eq!(m.method_string(), format!("catmull-clark:{MAX_LEVEL}"));
        for _ in 0..10 {
            m.step(false);
        }
        assert_eq!(m.method_string(), "catmull-clark:0");
        m.select(4);
        m.step(true);
        assert_eq!(m.method_string(), "lagrange-curve:32");
        m.step(false);
        m.step(false);
        assert_eq!(m.method_string(), "lagrange-curve:8");
        m.select(3);
        assert_eq!(m.method_string(), "catmull-clark:0");
        m.select(5);
        assert!(!m.step(true));
    }
}
