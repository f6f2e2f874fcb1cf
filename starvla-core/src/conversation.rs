//! A vision-language training sample for co-training (LLaVA-style chat data): images and the
//! conversation text, split into segments that do or do not carry the loss (assistant turns do).

use crate::example::RgbImage;

/// One span of the conversation's text.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Segment {
    pub text: String,
    /// Whether its tokens are predicted (HF `labels` != -100).
    pub loss: bool,
}

/// A chat sample: images in `<image>` order and the rendered text as segments.
#[derive(Debug, Clone, PartialEq)]
pub struct Conversation {
    pub images: Vec<RgbImage>,
    pub segments: Vec<Segment>,
}
