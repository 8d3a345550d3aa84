//! `[preprocess]`: the model's input normalization as the training config states it. Its defaults
//! are the recipe's (each frame standardized by its own mean and standard deviation, the Leddar
//! as a ground profile); a trained model records the result as [`curb_data::Preprocess`], whose
//! own defaults (fixed mean and std, the Leddar as ranges) are what a metadata field left out
//! means, so files written before keep their meaning.
use curb_data::{GroundProfile, ImagePreprocess, LeddarPreprocess, Preprocess};
use serde::{Deserialize, Serialize};

/// `[preprocess]`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PreprocessSection {
    /// `[preprocess.image]`.
    pub image: ImageSection,
    /// `[preprocess.leddar]`.
    pub leddar: LeddarSection,
}

/// `[preprocess.image]` (see [`curb_data::ImagePreprocess`]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ImageSection {
    /// Subtracted after scaling to [0, 1] (without `per_frame`).
    pub mean: f32,
    /// Divisor after subtracting the mean (without `per_frame`; > 0).
    pub std: f32,
    /// Standardize each frame by its own mean and standard deviation (default true: another
    /// camera's exposure and gain then give the same input).
    pub per_frame: bool,
}

impl Default for ImageSection {
    fn default() -> Self {
        let fixed = ImagePreprocess::default();
        ImageSection {
            mean: fixed.mean,
            std: fixed.std,
            per_frame: true,
        }
    }
}

/// What the network's 16 Leddar inputs are.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum LeddarInput {
    /// Heights above the pavement at fixed forward distances, from the dataset's own mounting
    /// geometry (`[preprocess.leddar.ground]`): the same whatever the mounting height and fan.
    #[default]
    Ground,
    /// The 16 distances, clipped, offset and scaled (`no_echo_fill_m` … `scale_m`).
    Ranges,
}

/// `[preprocess.leddar]` (see [`curb_data::LeddarPreprocess`]); metres.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LeddarSection {
    /// `ground` (default) or `ranges`.
    pub input: LeddarInput,
    /// Value a no-echo channel takes before clipping, metres (ranges; with the ground profile it
    /// only fills a frame without any echo, as do the three below).
    pub no_echo_fill_m: f32,
    /// Distances are clipped to at most this, metres (> 0).
    pub clip_m: f32,
    /// Subtracted after clipping, metres.
    pub offset_m: f32,
    /// Divisor after subtracting the offset, metres (> 0).
    pub scale_m: f32,
    /// The ground profile's parameters (`input = "ground"`; left out = curb-data's defaults).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ground: Option<GroundProfile>,
}

impl Default for LeddarSection {
    fn default() -> Self {
        let ranges = LeddarPreprocess::default();
        LeddarSection {
            input: LeddarInput::Ground,
            no_echo_fill_m: ranges.no_echo_fill_m,
            clip_m: ranges.clip_m,
            offset_m: ranges.offset_m,
            scale_m: ranges.scale_m,
            ground: None,
        }
    }
}

impl PreprocessSection {
    /// The preprocessing a model trained with this config records and runs.
    pub fn resolve(&self) -> Preprocess {
        let (i, l) = (&self.image, &self.leddar);
        Preprocess {
            image: ImagePreprocess {
                mean: i.mean,
                std: i.std,
                per_frame: i.per_frame,
            },
            leddar: LeddarPreprocess {
                no_echo_fill_m: l.no_echo_fill_m,
                clip_m: l.clip_m,
                offset_m: l.offset_m,
                scale_m: l.scale_m,
                ground: match l.input {
                    LeddarInput::Ground => Some(l.ground.unwrap_or_default()),
                    LeddarInput::Ranges => None,
                },
            },
        }
    }

    /// Range checks: `Err` holds the dotted key and the message.
    pub fn check(&self) -> std::result::Result<(), (String, String)> {
        if self.leddar.input == LeddarInput::Ranges && self.leddar.ground.is_some() {
            return Err((
                "preprocess.leddar.ground".into(),
                "is set, but preprocess.leddar.input = \"ranges\" does not use it: remove the \
                 table or set input = \"ground\""
                    .into(),
            ));
        }
        let p = self.resolve();
        p.image
            .check()
            .map_err(|m| ("preprocess.image".to_string(), m))?;
        p.leddar
            .check()
            .map_err(|m| ("preprocess.leddar".to_string(), m))
    }
}

impl From<Preprocess> for PreprocessSection {
    /// The config section that resolves to `p` (to name what differs from a checkpoint's).
    fn from(p: Preprocess) -> Self {
        let (i, l) = (p.image, p.leddar);
        PreprocessSection {
            image: ImageSection {
                mean: i.mean,
                std: i.std,
                per_frame: i.per_frame,
            },
            leddar: LeddarSection {
                input: if l.ground.is_some() {
                    LeddarInput::Ground
                } else {
                    LeddarInput::Ranges
                },
                no_echo_fill_m: l.no_echo_fill_m,
                clip_m: l.clip_m,
                offset_m: l.offset_m,
                scale_m: l.scale_m,
                ground: l.ground,
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> PreprocessSection {
        toml::from_str(text).unwrap_or_else(|e| panic!("{text}: {e}"))
    }

    #[test]
    fn the_recipe_standardizes_each_frame_and_gives_the_ground_profile() {
        let p = PreprocessSection::default().resolve();
        assert!(p.image.per_frame);
        assert_eq!(p.leddar.ground, Some(GroundProfile::default()));
        // A partial table keeps the recipe's other keys.
        let p = parse("[image]\nmean = 0.4\n").resolve();
        assert!(p.image.per_frame && p.leddar.ground.is_some());
        assert_eq!(p.image.mean, 0.4);
    }

    #[test]
    fn ranges_and_fixed_standardization_are_said_in_so_many_words() {
        let p = parse("[image]\nper_frame = false\n[leddar]\ninput = \"ranges\"\n").resolve();
        assert_eq!(p, Preprocess::default());
        let g = parse("[leddar.ground]\ndx_m = 0.25\n").resolve();
        assert_eq!(g.leddar.ground.map(|g| g.dx_m), Some(0.25));
        assert_eq!(g.leddar.ground.and_then(|g| g.no_echo_height_m), None);
        let m = parse("[leddar.ground]\nno_echo_height_m = -0.5\n").resolve();
        assert_eq!(m.leddar.ground.and_then(|g| g.no_echo_height_m), Some(-0.5));
        let both = parse("[leddar]\ninput = \"ranges\"\n[leddar.ground]\ndx_m = 0.25\n");
        let key = both.check().map(|_| String::new()).unwrap_or_else(|e| e.0);
        assert_eq!(key, "preprocess.leddar.ground");
        assert!(toml::from_str::<PreprocessSection>("[leddar]\ninput = \"rays\"\n").is_err());
    }

    #[test]
    fn a_checkpoints_preprocessing_comes_back_through_the_section() {
        let ground = Preprocess {
            leddar: LeddarPreprocess {
                ground: Some(GroundProfile {
                    dx_m: 0.3,
                    ..GroundProfile::default()
                }),
                ..LeddarPreprocess::default()
            },
            ..Preprocess::default()
        };
        let marked = Preprocess {
            leddar: LeddarPreprocess {
                ground: Some(GroundProfile {
                    no_echo_height_m: Some(-0.5),
                    ..GroundProfile::default()
                }),
                ..LeddarPreprocess::default()
            },
            ..Preprocess::default()
        };
        for p in [
            Preprocess::default(),
            ground,
            marked,
            PreprocessSection::default().resolve(),
        ] {
            let s = PreprocessSection::from(p);
            assert_eq!(s.resolve(), p);
            let text = toml::to_string(&s).unwrap_or_else(|e| panic!("{e}"));
            assert_eq!(parse(&text).resolve(), p, "{text}");
        }
    }
}
