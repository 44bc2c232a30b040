//! What a raw encoding is: the one table of ROS `sensor_msgs/image_encodings` and
//! `foxglove.RawImage` encodings ghlog knows, with each one's memory layout and what its pixels
//! hold. Every other place (the camera choice, `info`, the decoder, error messages) asks here.

/// What a camera topic's frames hold (for an encoding, from this table; for a compressed frame
/// or a video, `crate::content` decides).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Content {
    /// Colour frames (RGB, BGR, RGBA, BGRA, YUV, Bayer; colour JPEG, PNG, WebP).
    Colour,
    /// One channel of brightness: an infrared or greyscale camera (`mono8`, `mono16`, a grey
    /// JPEG).
    Mono,
    /// Distances (`16UC1`, `32FC1`, `compressedDepth`).
    Depth,
    /// An encoding that is none of those (`32FC3`, ...).
    Other,
}

impl Content {
    /// Whether a topic of this content is labelled without `--topic` naming it.
    pub fn labelled_by_default(self) -> bool {
        self == Content::Colour
    }

    /// The word for it in a summary.
    pub fn describe(self) -> &'static str {
        match self {
            Content::Colour => "a colour camera",
            Content::Mono => "a single-channel camera (infrared or greyscale)",
            Content::Depth => "a depth image",
            Content::Other => "not a colour image",
        }
    }
}

/// Bytes of one sample (one channel of one pixel).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Depth {
    /// 8-bit unsigned.
    U8,
    /// 16-bit unsigned.
    U16,
    /// Signed or floating-point samples (`16SC1`, `32FC1`, ...): distances or measurements,
    /// not pixels ghlog converts.
    Other(u8),
}

impl Depth {
    /// Bytes a sample takes.
    pub fn bytes(self) -> usize {
        match self {
            Depth::U8 => 1,
            Depth::U16 => 2,
            Depth::Other(b) => usize::from(b),
        }
    }
}

/// The order of the channels of a packed pixel.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Order {
    /// Red first (`rgb8`, `rgba16`).
    Rgb,
    /// Blue first (`bgr8`, `bgra16`).
    Bgr,
    /// No colour order stated (`8UC3`): kept as stored.
    Unstated,
}

/// Which colour the top-left 2x2 block of a Bayer mosaic starts with, row by row.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BayerPattern {
    /// R G / G B (`bayer_rggb8`: OpenCV's `BayerBG`).
    Rggb,
    /// B G / G R (`bayer_bggr8`: OpenCV's `BayerRG`).
    Bggr,
    /// G B / R G (`bayer_gbrg8`: OpenCV's `BayerGR`).
    Gbrg,
    /// G R / B G (`bayer_grbg8`: OpenCV's `BayerGB`).
    Grbg,
}

/// The order of the bytes of two pixels of packed 4:2:2 YUV.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Yuv422Order {
    /// U Y0 V Y1 (ROS `yuv422`, Foxglove `uyvy`).
    Uyvy,
    /// Y0 U Y1 V (ROS `yuv422_yuy2`, Foxglove `yuyv`).
    Yuyv,
}

/// A plane of luma followed by a plane of interleaved chroma.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SemiPlanar {
    /// 4:2:0, U before V.
    Nv12,
    /// 4:2:0, V before U.
    Nv21,
    /// 4:4:4, U before V.
    Nv24,
}

/// How the bytes of a raw image are laid out.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Layout {
    /// Each pixel's channels side by side.
    Packed {
        /// Channels a pixel.
        channels: u8,
        /// Sample size.
        depth: Depth,
        /// Channel order of a colour pixel.
        order: Order,
    },
    /// One colour sample a pixel under a colour filter array.
    Bayer {
        /// The mosaic.
        pattern: BayerPattern,
        /// 8 or 16 bits.
        depth: Depth,
    },
    /// Packed 4:2:2 YUV, two bytes a pixel.
    Yuv422(Yuv422Order),
    /// Semi-planar YUV (`step` is the luma row's bytes, the chroma plane follows the luma's
    /// `height` rows).
    SemiPlanar(SemiPlanar),
}

/// One raw encoding as ghlog understands it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Encoding {
    /// Memory layout.
    pub layout: Layout,
    /// What the pixels hold.
    pub content: Content,
}

impl Encoding {
    /// The encoding of a message's `encoding` field (case as ROS writes it or not), `None` when
    /// it is none that ROS or Foxglove define.
    pub fn parse(name: &str) -> Option<Encoding> {
        let e = name.trim().to_ascii_lowercase();
        let packed = |channels, depth, order, content| Encoding {
            layout: Layout::Packed {
                channels,
                depth,
                order,
            },
            content,
        };
        let colour = Content::Colour;
        Some(match e.as_str() {
            "rgb8" => packed(3, Depth::U8, Order::Rgb, colour),
            "bgr8" => packed(3, Depth::U8, Order::Bgr, colour),
            "rgba8" => packed(4, Depth::U8, Order::Rgb, colour),
            "bgra8" => packed(4, Depth::U8, Order::Bgr, colour),
            "rgb16" => packed(3, Depth::U16, Order::Rgb, colour),
            "bgr16" => packed(3, Depth::U16, Order::Bgr, colour),
            "rgba16" => packed(4, Depth::U16, Order::Rgb, colour),
            "bgra16" => packed(4, Depth::U16, Order::Bgr, colour),
            "mono8" => packed(1, Depth::U8, Order::Unstated, Content::Mono),
            "mono16" => packed(1, Depth::U16, Order::Unstated, Content::Mono),
            "yuv422" | "uyvy" => Encoding {
                layout: Layout::Yuv422(Yuv422Order::Uyvy),
                content: colour,
            },
            "yuv422_yuy2" | "yuyv" => Encoding {
                layout: Layout::Yuv422(Yuv422Order::Yuyv),
                content: colour,
            },
            "nv12" => semi_planar(SemiPlanar::Nv12),
            "nv21" => semi_planar(SemiPlanar::Nv21),
            "nv24" => semi_planar(SemiPlanar::Nv24),
            _ => return bayer(&e).or_else(|| cv_type(&e)),
        })
    }

    /// Bytes one row of `width` pixels takes (the luma row for semi-planar YUV).
    pub fn row_bytes(self, width: u32) -> u64 {
        let w = u64::from(width);
        match self.layout {
            Layout::Packed {
                channels, depth, ..
            } => w * u64::from(channels) * depth.bytes() as u64,
            Layout::Bayer { depth, .. } => w * depth.bytes() as u64,
            Layout::Yuv422(_) => w.div_ceil(2) * 4,
            // The chroma rows of 4:2:0 hold a U and a V for each two columns.
            Layout::SemiPlanar(SemiPlanar::Nv12 | SemiPlanar::Nv21) => w.div_ceil(2) * 2,
            Layout::SemiPlanar(SemiPlanar::Nv24) => w,
        }
    }

    /// Bytes the whole image takes at `step` bytes a row: `height` rows, and for semi-planar YUV
    /// the chroma plane after them (half the rows of `step` bytes for 4:2:0, `height` rows of
    /// twice `step` for 4:4:4).
    pub fn image_bytes(self, step: u32, height: u32) -> u64 {
        let (step, h) = (u64::from(step), u64::from(height));
        match self.layout {
            Layout::SemiPlanar(SemiPlanar::Nv12 | SemiPlanar::Nv21) => step * (h + h.div_ceil(2)),
            Layout::SemiPlanar(SemiPlanar::Nv24) => step * h * 3,
            _ => step * h,
        }
    }

    /// Whether ghlog turns it into pixels (signed and floating-point images are measurements,
    /// not pictures).
    pub fn decodable(self) -> bool {
        match self.layout {
            Layout::Packed { depth, .. } | Layout::Bayer { depth, .. } => {
                matches!(depth, Depth::U8 | Depth::U16)
            }
            Layout::Yuv422(_) | Layout::SemiPlanar(_) => true,
        }
    }
}

fn semi_planar(kind: SemiPlanar) -> Encoding {
    Encoding {
        layout: Layout::SemiPlanar(kind),
        content: Content::Colour,
    }
}

/// `bayer_rggb8`, `bayer_bggr16`, ...
fn bayer(e: &str) -> Option<Encoding> {
    let rest = e.strip_prefix("bayer_")?;
    let (pattern, bits) = rest.split_at_checked(4)?;
    let pattern = match pattern {
        "rggb" => BayerPattern::Rggb,
        "bggr" => BayerPattern::Bggr,
        "gbrg" => BayerPattern::Gbrg,
        "grbg" => BayerPattern::Grbg,
        _ => return None,
    };
    let depth = match bits {
        "8" => Depth::U8,
        "16" => Depth::U16,
        _ => return None,
    };
    Some(Encoding {
        layout: Layout::Bayer { pattern, depth },
        content: Content::Colour,
    })
}

/// OpenCV's type names `8UC1` .. `64FC4` (and `8UC`, `8UC(n)` as `8UC1`, `8UCn`).
fn cv_type(e: &str) -> Option<Encoding> {
    let (bits, rest) = e.split_at(e.find(|c: char| !c.is_ascii_digit())?);
    let mut chars = rest.chars();
    let kind = chars.next()?;
    if chars.next()? != 'c' {
        return None;
    }
    let n = chars.as_str().trim_start_matches('(').trim_end_matches(')');
    let channels: u8 = if n.is_empty() { 1 } else { n.parse().ok()? };
    if !(1..=4).contains(&channels) {
        return None;
    }
    let depth = match (bits, kind) {
        ("8", 'u') => Depth::U8,
        ("16", 'u') => Depth::U16,
        ("8" | "16" | "32", 's') | ("32" | "64", 'f') => Depth::Other(bits.parse::<u8>().ok()? / 8),
        _ => return None,
    };
    let content = match (channels, depth) {
        (1, Depth::U8) => Content::Mono,
        (1, _) => Content::Depth,
        (3 | 4, Depth::U8 | Depth::U16) => Content::Colour,
        _ => Content::Other,
    };
    Some(Encoding {
        layout: Layout::Packed {
            channels,
            depth,
            order: Order::Unstated,
        },
        content,
    })
}

/// The raw encodings ghlog turns into pixels, for error messages and docs.
pub const DECODABLE: &str =
    "rgb8, bgr8, rgba8, bgra8, rgb16, bgr16, rgba16, bgra16, mono8, mono16, \
bayer_{rggb,bggr,gbrg,grbg}{8,16}, yuv422 (uyvy), yuv422_yuy2 (yuyv), nv12, nv21, nv24, \
8UC1-4, 16UC1-4";

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_ros_and_foxglove_encoding_has_its_layout_and_content() {
        let colour = [
            "rgb8",
            "BGR8",
            "rgba8",
            "bgra8",
            "rgb16",
            "bgr16",
            "rgba16",
            "bgra16",
            "8UC3",
            "8UC4",
            "16UC3",
            "16UC4",
            "yuv422",
            "yuv422_yuy2",
            "uyvy",
            "yuyv",
            "nv12",
            "nv21",
            "nv24",
            "bayer_rggb8",
            "bayer_bggr8",
            "bayer_gbrg8",
            "bayer_grbg8",
            "bayer_rggb16",
            "bayer_bggr16",
            "bayer_gbrg16",
            "bayer_grbg16",
        ];
        for e in colour {
            let enc = Encoding::parse(e).unwrap_or_else(|| panic!("{e}"));
            assert_eq!(enc.content, Content::Colour, "{e}");
            assert!(enc.decodable(), "{e}");
        }
        for e in ["mono8", "mono16", "8UC1"] {
            assert_eq!(Encoding::parse(e).unwrap().content, Content::Mono, "{e}");
        }
        for e in ["16UC1", "16SC1", "32FC1", "32SC1", "64FC1"] {
            assert_eq!(Encoding::parse(e).unwrap().content, Content::Depth, "{e}");
        }
        for e in ["32FC3", "8SC3", "64FC4"] {
            let enc = Encoding::parse(e).unwrap();
            assert_eq!(enc.content, Content::Other, "{e}");
            assert!(!enc.decodable(), "{e}");
        }
        for e in ["bayer_rgbg8", "bayer_rggb12", "9UC1", "8UC5", "jpeg", ""] {
            assert_eq!(Encoding::parse(e), None, "{e}");
        }
    }

    #[test]
    fn rows_and_planes_take_what_the_layout_needs() {
        let bytes = |e: &str, w, step, h| {
            let enc = Encoding::parse(e).unwrap();
            (enc.row_bytes(w), enc.image_bytes(step, h))
        };
        assert_eq!(bytes("rgb16", 5, 30, 2), (30, 60));
        assert_eq!(bytes("bayer_grbg16", 4, 8, 2), (8, 16));
        assert_eq!(bytes("yuv422", 4, 8, 2), (8, 16));
        // Odd width: the last pair is whole in the row.
        assert_eq!(bytes("yuyv", 5, 12, 1), (12, 12));
        assert_eq!(bytes("nv12", 4, 4, 3), (4, 4 * 5));
        assert_eq!(bytes("nv21", 3, 4, 2), (4, 4 * 3));
        assert_eq!(bytes("nv24", 4, 4, 3), (4, 4 * 9));
        assert_eq!(bytes("32FC1", 3, 12, 1), (12, 12));
    }
}
