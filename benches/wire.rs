//! `cargo bench --bench wire`: the plant link's codec, per lockstep step,
//! on each side. The emulator's step messages encoded (PX4's simulator API:
//! HIL_SENSOR, HIL_STATE_QUATERNION, ODOMETRY and, one step in ten,
//! HIL_GPS; the plant protocol: ODOMETRY) and decoded by the stream
//! decoder a TCP link uses; the answer (HIL_ACTUATOR_CONTROLS) likewise.
//! Both ends of a step pay these on its critical path (docs/PERFORMANCE.md).

use criterion::{black_box, criterion_group, criterion_main, Criterion};
use mavlink::dialects::common::MavMessage;
use mavlink::MavHeader;
use planar_sim::emulator::{Emulator, EmulatorConfig, Px4Sim};
use planar_sim::wire::{decode_frames, encode, StreamDecoder};
use planar_sim::{ned, Input, State};

fn header() -> MavHeader {
    MavHeader { system_id: 1, component_id: 1, sequence: 0 }
}

fn step_bytes(emu: &mut Emulator, msgs: &mut Vec<MavMessage>, out: &mut Vec<u8>) {
    msgs.clear();
    if emu.cfg.px4.is_some() {
        emu.px4_messages(msgs);
    } else {
        msgs.push(emu.state_message());
    }
    out.clear();
    for m in msgs.iter() {
        planar_sim::wire::encode_into(out, header(), m);
    }
}

fn codec(c: &mut Criterion) {
    let x0 = State::new(0.0, 5.0, 0.0, 0.0, 0.0, 0.0);
    for (name, px4) in [("px4_api", Some(Px4Sim::default())), ("plant_protocol", None)] {
        let mut emu = Emulator::new(EmulatorConfig { x0, px4, ..Default::default() });
        let (mut msgs, mut bytes) = (Vec::new(), Vec::new());
        c.bench_function(&format!("{name}/encode_step"), |b| {
            b.iter(|| {
                emu.step();
                step_bytes(&mut emu, &mut msgs, &mut bytes);
                black_box(bytes.len())
            })
        });
        // a step with HIL_GPS, as one in ten is
        while {
            emu.step();
            step_bytes(&mut emu, &mut msgs, &mut bytes);
            msgs.len() < 4 && px4.is_some()
        } {}
        let (mut dec, mut frames) = (StreamDecoder::default(), Vec::new());
        c.bench_function(&format!("{name}/decode_step"), |b| {
            b.iter(|| {
                dec.push(black_box(&bytes), &mut frames);
                let n = frames.len();
                frames.clear();
                n
            })
        });
    }
    let p = planar_sim::PlanarParams::default();
    let answer = encode(
        header(),
        &MavMessage::HIL_ACTUATOR_CONTROLS(ned::actuator_controls(
            Input::new(p.hover_thrust(), 0.1),
            &p,
            42,
            true,
            true,
        )),
    );
    let (mut dec, mut frames) = (StreamDecoder::default(), Vec::new());
    c.bench_function("answer/decode_stream", |b| {
        b.iter(|| {
            dec.push(black_box(&answer), &mut frames);
            frames.clear();
        })
    });
    c.bench_function("answer/decode_datagram", |b| b.iter(|| decode_frames(black_box(&answer)).len()));
}

criterion_group!(benches, codec);
criterion_main!(benches);
