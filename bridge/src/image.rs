//! The downward camera over MAVLink's image transmission protocol, both directions.
//!
//! Each decision step the camera component (compid 100) sends DATA_TRANSMISSION_HANDSHAKE
//! (type RAW8U, 16 x 16, 256 bytes, 2 packets of 253) and then two ENCAPSULATED_DATA packets
//! with `seqnr` 0 and 1. Pixels travel as bytes, `round(v * 255)`; every consumer turns them
//! back with [`dequantize`], so training, evaluation and SITL see the same values.

use mavlink::dialects::ardupilotmega::{
    DATA_TRANSMISSION_HANDSHAKE_DATA, ENCAPSULATED_DATA_DATA, MavMessage, MavlinkDataStreamType,
};

/// MAVLink component id of the camera (MAV_COMP_ID_CAMERA).
pub const CAMERA_COMPONENT_ID: u8 = 100;
/// Image side, pixels.
pub const IMAGE_PX: usize = 16;
/// Bytes in one image.
pub const IMAGE_BYTES: usize = IMAGE_PX * IMAGE_PX;
/// Payload bytes of one ENCAPSULATED_DATA packet.
pub const PACKET_PAYLOAD: usize = 253;
/// Packets per image.
pub const PACKETS: usize = IMAGE_BYTES.div_ceil(PACKET_PAYLOAD);

/// A grey value 0..1 as the byte that travels (NaN is black).
#[inline]
pub fn quantize(v: f32) -> u8 {
    if v.is_nan() {
        return 0;
    }
    // Rounding half away from zero, as `f32::round`, without its libm call (it is on the
    // camera's path for every pixel of every frame): for 0 <= x <= 255 the fraction
    // `x - trunc(x)` is exact in f32.
    let x = v.clamp(0.0, 1.0) * 255.0;
    let whole = x as u8;
    whole + u8::from(x - f32::from(whole) >= 0.5)
}

/// The byte back as a grey value 0..1.
#[inline]
pub fn dequantize(b: u8) -> f32 {
    f32::from(b) / 255.0
}

/// The three messages that carry one image.
pub fn encode_image(pixels: &[u8; IMAGE_BYTES]) -> [MavMessage; 1 + PACKETS] {
    let handshake = MavMessage::DATA_TRANSMISSION_HANDSHAKE(DATA_TRANSMISSION_HANDSHAKE_DATA {
        size: IMAGE_BYTES as u32,
        width: IMAGE_PX as u16,
        height: IMAGE_PX as u16,
        packets: PACKETS as u16,
        mavtype: MavlinkDataStreamType::MAVLINK_DATA_STREAM_IMG_RAW8U,
        payload: PACKET_PAYLOAD as u8,
        jpg_quality: 0,
    });
    let packet = |seq: usize| {
        let mut data = [0u8; PACKET_PAYLOAD];
        let chunk = &pixels[seq * PACKET_PAYLOAD..((seq + 1) * PACKET_PAYLOAD).min(IMAGE_BYTES)];
        data[..chunk.len()].copy_from_slice(chunk);
        MavMessage::ENCAPSULATED_DATA(ENCAPSULATED_DATA_DATA {
            seqnr: seq as u16,
            data,
        })
    };
    [handshake, packet(0), packet(1)]
}

/// Reassembles images from the message stream of one camera.
#[derive(Debug, Clone, Default)]
pub struct ImageAssembler {
    expecting: bool,
    buf: Vec<u8>,
    next_seq: u16,
    /// Images dropped because a packet was missing or out of order.
    pub broken: u64,
}

impl ImageAssembler {
    /// Feeds one message; returns a complete image when its last packet arrives.
    pub fn apply(&mut self, msg: &MavMessage) -> Option<[u8; IMAGE_BYTES]> {
        match msg {
            MavMessage::DATA_TRANSMISSION_HANDSHAKE(h) => {
                if self.expecting {
                    self.broken += 1;
                }
                let ours = h.mavtype == MavlinkDataStreamType::MAVLINK_DATA_STREAM_IMG_RAW8U
                    && usize::from(h.width) == IMAGE_PX
                    && usize::from(h.height) == IMAGE_PX
                    && h.size as usize == IMAGE_BYTES;
                self.expecting = ours;
                self.buf.clear();
                self.next_seq = 0;
                None
            }
            MavMessage::ENCAPSULATED_DATA(d) if self.expecting => {
                if d.seqnr != self.next_seq {
                    self.expecting = false;
                    self.broken += 1;
                    return None;
                }
                let want = (IMAGE_BYTES - self.buf.len()).min(PACKET_PAYLOAD);
                self.buf.extend_from_slice(&d.data[..want]);
                self.next_seq += 1;
                if self.buf.len() < IMAGE_BYTES {
                    return None;
                }
                self.expecting = false;
                let mut img = [0u8; IMAGE_BYTES];
                img.copy_from_slice(&self.buf);
                Some(img)
            }
            _ => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_image_round_trips() {
        let mut px = [0u8; IMAGE_BYTES];
        for (i, p) in px.iter_mut().enumerate() {
            *p = (i * 7 % 256) as u8;
        }
        let msgs = encode_image(&px);
        let mut asm = ImageAssembler::default();
        assert_eq!(asm.apply(&msgs[0]), None);
        assert_eq!(asm.apply(&msgs[1]), None);
        assert_eq!(asm.apply(&msgs[2]), Some(px));
        assert_eq!(asm.broken, 0);
    }

    #[test]
    fn a_lost_packet_drops_that_image_only() {
        let px = [9u8; IMAGE_BYTES];
        let msgs = encode_image(&px);
        let mut asm = ImageAssembler::default();
        asm.apply(&msgs[0]);
        assert_eq!(asm.apply(&msgs[2]), None, "packet 0 was lost");
        assert_eq!(asm.broken, 1);
        for m in &msgs[..2] {
            asm.apply(m);
        }
        assert_eq!(asm.apply(&msgs[2]), Some(px));
    }

    #[test]
    fn quantization_is_round_to_nearest() {
        assert_eq!(quantize(0.0), 0);
        assert_eq!(quantize(1.0), 255);
        assert_eq!(quantize(0.5), 128);
        // The same as `f32::round` on every grey the world renders and many it does not.
        for i in 0..=1_000_000u32 {
            let v = i as f32 / 1_000_000.0;
            let want = (v.clamp(0.0, 1.0) * 255.0).round() as u8;
            assert_eq!(quantize(v), want, "{v}");
            let at_half = (f32::from(i as u8) + 0.5) / 255.0;
            assert_eq!(
                quantize(at_half),
                (at_half * 255.0).round() as u8,
                "{at_half}"
            );
        }
        assert_eq!(quantize(-3.0), 0);
        assert_eq!(quantize(f32::NAN), 0);
        for b in 0..=255u8 {
            assert_eq!(quantize(dequantize(b)), b);
        }
    }
}
