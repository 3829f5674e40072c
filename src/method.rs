//! The shading methods, as one data type that parses from and prints to the strings the
//! CLI, the TUI, the experiment files and the CSV tables all use.

use std::fmt;
use std::str::FromStr;

use crate::error::Error;

/// How vertex normals average the normals of the faces around a vertex.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum NormalWeight {
    /// Plain mean of the unit face normals: the paper's rule.
    #[default]
    Mean,
    /// Weighted by face area.
    Area,
    /// Weighted by the face's corner angle at the vertex (Thürmer and Wüthrich).
    Angle,
}

/// The rule for the mid-edge normals of the quadratic Lagrange triangle.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum MidEdgeRule {
    /// Normalised mean of the two vertex normals.
    Average,
    /// The PN-triangle rule (Vlachos et al. 2001): the vertex normals' mean reflected in the
    /// plane perpendicular to the edge.
    #[default]
    Pn,
    /// Normalised mean of the two face normals across the edge.
    Faces,
}

/// Where the three nodes of a Lagrange curve sit on its parameter axis.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum NodePlacement {
    /// t = 0, 1, 2, as the paper writes it.
    #[default]
    Uniform,
    /// Spacing proportional to the distances between the vertices.
    Chord,
}

/// A subdivision scheme.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Scheme {
    /// Midpoint subdivision: positions do not move.
    Simple,
    /// Catmull-Clark on general polygon meshes.
    CatmullClark,
    /// Loop on triangle meshes, with Loop's original weights (as OpenSubdiv).
    Loop,
    /// Loop with Warren's simplified vertex weights.
    LoopWarren,
}

/// How `lagrange-surface` shades its curved patches.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum PatchShading {
    /// The patch's own normal, from its derivatives.
    #[default]
    Geometric,
    /// The `lagrange-quadratic` normal field over the patch's barycentrics.
    Quadratic,
}

/// A shading method and its parameters.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Method {
    /// One normal per face ("simple ray tracing" in the paper).
    Flat,
    /// Barycentric interpolation of vertex normals.
    Phong(NormalWeight),
    /// `levels` rounds of a subdivision scheme, then flat or (with `smooth`) phong shading.
    Subdivide {
        scheme: Scheme,
        levels: u32,
        smooth: bool,
    },
    /// The paper's method: per-face Lagrange curves sampled `samples` times, nearest sample
    /// among the face and its edge neighbours.
    LagrangeCurve { samples: u32, nodes: NodePlacement },
    /// The 6-node quadratic Lagrange triangle over barycentrics.
    LagrangeQuadratic(MidEdgeRule),
    /// The quadratic Lagrange triangle (Phong Tessellation nodes) traced as a curved
    /// surface; the shape factor is held in thousandths so the method stays `Eq + Hash`.
    LagrangeSurface {
        alpha_milli: u16,
        shading: PatchShading,
    },
}

impl Method {
    /// The methods of the paper followed by the ones lagrt adds, at their usual settings.
    pub const ALL: [Method; 8] = [
        Method::Flat,
        Method::Subdivide {
            scheme: Scheme::Simple,
            levels: 1,
            smooth: false,
        },
        Method::Subdivide {
            scheme: Scheme::CatmullClark,
            levels: 1,
            smooth: false,
        },
        Method::LagrangeCurve {
            samples: 16,
            nodes: NodePlacement::Uniform,
        },
        Method::Phong(NormalWeight::Mean),
        Method::LagrangeQuadratic(MidEdgeRule::Pn),
        Method::Subdivide {
            scheme: Scheme::Loop,
            levels: 1,
            smooth: false,
        },
        Method::Subdivide {
            scheme: Scheme::CatmullClark,
            levels: 2,
            smooth: true,
        },
    ];

    /// The shape factor of [`Method::LagrangeSurface`].
    pub fn alpha(alpha_milli: u16) -> f32 {
        f32::from(alpha_milli) / 1000.0
    }

    /// True when shading interpolates normals (so shadow-terminator handling applies).
    pub fn interpolates_normals(&self) -> bool {
        match self {
            Method::Flat => false,
            Method::Subdivide { smooth, .. } => *smooth,
            // Curved geometry: shadows start on the traced surface.
            Method::LagrangeSurface { .. } => false,
            _ => true,
        }
    }
}

impl fmt::Display for Scheme {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Scheme::Simple => "simple",
            Scheme::CatmullClark => "catmull-clark",
            Scheme::Loop | Scheme::LoopWarren => "loop",
        })
    }
}

impl fmt::Display for Method {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            Method::Flat => f.write_str("flat"),
            Method::Phong(NormalWeight::Mean) => f.write_str("phong"),
            Method::Phong(NormalWeight::Area) => f.write_str("phong:area"),
            Method::Phong(NormalWeight::Angle) => f.write_str("phong:angle"),
            Method::Subdivide {
                scheme,
                levels,
                smooth,
            } => {
                let weights = if scheme == Scheme::LoopWarren {
                    ":warren"
                } else {
                    ""
                };
                let smooth = if smooth { "+phong" } else { "" };
                write!(f, "{scheme}:{levels}{weights}{smooth}")
            }
            Method::LagrangeCurve { samples, nodes } => {
                write!(f, "lagrange-curve:{samples}")?;
                match nodes {
                    NodePlacement::Uniform => Ok(()),
                    NodePlacement::Chord => f.write_str(":chord"),
                }
            }
            Method::LagrangeQuadratic(rule) => f.write_str(match rule {
                MidEdgeRule::Pn => "lagrange-quadratic",
                MidEdgeRule::Average => "lagrange-quadratic:average",
                MidEdgeRule::Faces => "lagrange-quadratic:faces",
            }),
            Method::LagrangeSurface {
                alpha_milli,
                shading,
            } => {
                f.write_str("lagrange-surface")?;
                let default = alpha_milli == LAGRANGE_SURFACE_ALPHA_MILLI;
                if !default || shading == PatchShading::Quadratic {
                    write!(f, ":{}", Method::alpha(alpha_milli))?;
                }
                match shading {
                    PatchShading::Geometric => Ok(()),
                    PatchShading::Quadratic => f.write_str(":quadratic"),
                }
            }
        }
    }
}

/// The method strings, for help texts and error messages.
pub const SYNTAX: &str = "flat, phong[:area|angle], simple:N, catmull-clark:N, \
loop:N[:warren] (each optionally +phong), lagrange-curve:K[:chord], \
lagrange-quadratic[:pn|average|faces], lagrange-surface[:ALPHA[:quadratic]]";

/// The default shape factor of `lagrange-surface`, 0.75 (Boubekeur and Alexa's), in
/// thousandths.
pub const LAGRANGE_SURFACE_ALPHA_MILLI: u16 = 750;

impl FromStr for Method {
    type Err = Error;

    fn from_str(s: &str) -> Result<Self, Error> {
        let bad = |why: &str| Error::new(format!("method '{s}': {why} (expected {SYNTAX})"));
        let (base, smooth) = match s.strip_suffix("+phong") {
            Some(b) => (b, true),
            None => (s, false),
        };
        let mut parts = base.split(':');
        let name = parts.next().unwrap_or("");
        let params: Vec<&str> = parts.collect();
        let number = |p: Option<&&str>, what: &str, lo: u32, hi: u32| -> Result<u32, Error> {
            let p = p.ok_or_else(|| bad(&format!("missing {what}")))?;
            let v: u32 = p
                .parse()
                .map_err(|_| bad(&format!("{what} '{p}' is not a whole number")))?;
            if (lo..=hi).contains(&v) {
                Ok(v)
            } else {
                Err(bad(&format!("{what} {v} is outside {lo}..={hi}")))
            }
        };
        let at_most = |n: usize| {
            if params.len() > n {
                Err(bad("too many parameters"))
            } else {
                Ok(())
            }
        };
        if smooth && !matches!(name, "simple" | "catmull-clark" | "loop") {
            return Err(bad("+phong follows a subdivision method"));
        }
        let method = match name {
            "flat" => {
                at_most(0)?;
                Method::Flat
            }
            "phong" => {
                at_most(1)?;
                Method::Phong(match params.first().copied() {
                    None | Some("mean") => NormalWeight::Mean,
                    Some("area") => NormalWeight::Area,
                    Some("angle") => NormalWeight::Angle,
                    Some(w) => return Err(bad(&format!("unknown weighting '{w}'"))),
                })
            }
            "simple" | "catmull-clark" | "loop" => {
                at_most(if name == "loop" { 2 } else { 1 })?;
                Method::Subdivide {
                    scheme: match (name, params.get(1).copied()) {
                        ("simple", _) => Scheme::Simple,
                        ("catmull-clark", _) => Scheme::CatmullClark,
                        (_, None | Some("loop")) => Scheme::Loop,
                        (_, Some("warren")) => Scheme::LoopWarren,
                        (_, Some(w)) => return Err(bad(&format!("unknown Loop weights '{w}'"))),
                    },
                    levels: number(params.first(), "level", 0, 8)?,
                    smooth,
                }
            }
            "lagrange-curve" => {
                at_most(2)?;
                Method::LagrangeCurve {
                    samples: number(params.first(), "sample count", 2, 1024)?,
                    nodes: match params.get(1).copied() {
                        None | Some("uniform") => NodePlacement::Uniform,
                        Some("chord") => NodePlacement::Chord,
                        Some(n) => return Err(bad(&format!("unknown node placement '{n}'"))),
                    },
                }
            }
            "lagrange-quadratic" => {
                at_most(1)?;
                Method::LagrangeQuadratic(match params.first().copied() {
                    None | Some("pn") => MidEdgeRule::Pn,
                    Some("average") => MidEdgeRule::Average,
                    Some("faces") => MidEdgeRule::Faces,
                    Some(r) => return Err(bad(&format!("unknown mid-edge rule '{r}'"))),
                })
            }
            "lagrange-surface" => {
                at_most(2)?;
                let alpha_milli = match params.first() {
                    None => LAGRANGE_SURFACE_ALPHA_MILLI,
                    Some(a) => {
                        let v: f64 = a
                            .parse()
                            .map_err(|_| bad(&format!("shape factor '{a}' is not a number")))?;
                        let milli = (v * 1000.0).round();
                        if !(0.0..=1.0).contains(&v) || (v * 1000.0 - milli).abs() > 1e-6 {
                            return Err(bad(&format!(
                                "shape factor {a} is not in 0..=1 with at most 3 decimals"
                            )));
                        }
                        milli as u16
                    }
                };
                Method::LagrangeSurface {
                    alpha_milli,
                    shading: match params.get(1).copied() {
                        None | Some("geometric") => PatchShading::Geometric,
                        Some("quadratic") => PatchShading::Quadratic,
                        Some(n) => return Err(bad(&format!("unknown patch shading '{n}'"))),
                    },
                }
            }
            _ => return Err(bad("unknown method")),
        };
        Ok(method)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn strings_round_trip() {
        for s in [
            "flat",
            "phong",
            "phong:area",
            "phong:angle",
            "simple:1",
            "catmull-clark:2",
            "catmull-clark:2+phong",
            "loop:3",
            "loop:2:warren",
            "loop:1:warren+phong",
            "simple:1+phong",
            "lagrange-curve:16",
            "lagrange-curve:8:chord",
            "lagrange-quadratic",
            "lagrange-quadratic:average",
            "lagrange-quadratic:faces",
            "lagrange-surface",
            "lagrange-surface:0.5",
            "lagrange-surface:0",
            "lagrange-surface:1",
            "lagrange-surface:0.125",
            "lagrange-surface:0.75:quadratic",
        ] {
            let m: Method = s.parse().unwrap();
            assert_eq!(m.to_string(), s);
        }
        assert_eq!(
            "lagrange-quadratic:pn".parse::<Method>().unwrap(),
            Method::LagrangeQuadratic(MidEdgeRule::Pn)
        );
        for m in Method::ALL {
            assert_eq!(m.to_string().parse::<Method>().unwrap(), m);
        }
        assert_eq!(
            "lagrange-surface:0.750:geometric"
                .parse::<Method>()
                .unwrap(),
            "lagrange-surface".parse::<Method>().unwrap()
        );
    }

    #[test]
    fn bad_strings_say_why() {
        for (s, why) in [
            ("gouraud", "unknown method"),
            ("simple", "missing level"),
            ("loop:x", "not a whole number"),
            ("phong+phong", "+phong"),
            ("loop:1:foo", "foo"),
            ("catmull-clark:1:warren", "too many"),
            ("lagrange-quadratic:foo", "foo"),
        ] {
            let e = s.parse::<Method>().unwrap_err().0;
            assert!(e.contains(why), "{s}: {e}");
        }
        for bad in [
            "lagrange-surface:1.5",
            "lagrange-surface:-0.1",
            "lagrange-surface:0.0001",
            "lagrange-surface:x",
            "lagrange-surface:NaN",
            "lagrange-surface:0.5:flat",
            "lagrange-surface:0.5:quadratic:1",
        ] {
            assert!(bad.parse::<Method>().is_err(), "{bad}");
        }
    }
}
