//! Every fuzz target (`fuzz/targets.rs`) over its seed corpus (`fuzz/corpus/NAME/`) and a
//! bounded, seeded mutation of each seed: what CI runs of the fuzzing without cargo-fuzz
//! (`scripts/fuzz` runs the real thing). A panic here is a crash the fuzzer would find.

#[path = "../../fuzz/targets.rs"]
mod targets;

use std::path::Path;

/// Mutations of each seed (bit flips, byte changes, cuts, repeats), from a fixed seed.
const MUTATIONS: usize = 300;

/// xorshift64*: a reproducible stream for the mutations.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n.max(1) as u64) as usize
    }
}

fn mutate(seed: &[u8], rng: &mut Rng) -> Vec<u8> {
    let mut d = seed.to_vec();
    for _ in 0..1 + rng.below(4) {
        match rng.below(5) {
            0 if !d.is_empty() => {
                let i = rng.below(d.len());
                d[i] ^= 1 << rng.below(8);
            }
            1 if !d.is_empty() => {
                let i = rng.below(d.len());
                d[i] = [0, 0xff, b'9', b'*', b'-', b'\n', b'"', 0x7f][rng.below(8)];
            }
            2 => d.truncate(rng.below(d.len() + 1)),
            3 if !d.is_empty() => {
                let (a, b) = (rng.below(d.len()), rng.below(d.len()));
                let piece = d[a.min(b)..a.max(b)].to_vec();
                let at = rng.below(d.len());
                d.splice(at..at, piece);
            }
            _ => d.push(rng.next() as u8),
        }
    }
    d
}

#[test]
fn every_fuzz_target_survives_its_seeds_and_their_mutations() {
    let corpus = Path::new(env!("CARGO_MANIFEST_DIR")).join("fuzz/corpus");
    for (name, target) in targets::TARGETS {
        let dir = corpus.join(name);
        let mut seeds: Vec<Vec<u8>> = std::fs::read_dir(&dir)
            .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
            .flatten()
            .map(|e| std::fs::read(e.path()).unwrap())
            .collect();
        assert!(!seeds.is_empty(), "target {name} has no seed in {}", dir.display());
        seeds.push(Vec::new());
        let mut rng = Rng(0x9E37_79B9_7F4A_7C15 ^ name.len() as u64);
        // The scenario compiler is the slowest target: fewer mutations keep the test short.
        let n = if *name == "scenario" { MUTATIONS / 10 } else { MUTATIONS };
        for seed in &seeds {
            target(seed);
            for _ in 0..n {
                target(&mutate(seed, &mut rng));
            }
        }
    }
}

#[test]
fn the_link_and_rdt_seeds_are_valid_packets() {
    // The corpus must reach past the length and CRC checks to fuzz the decoders themselves.
    let corpus = Path::new(env!("CARGO_MANIFEST_DIR")).join("fuzz/corpus");
    for f in ["state", "servo", "heartbeat", "status"] {
        let b = std::fs::read(corpus.join("link").join(f)).unwrap();
        rig::link::Packet::decode(&b).unwrap_or_else(|e| panic!("link seed {f}: {e}"));
    }
    let b = std::fs::read(corpus.join("rdt/records")).unwrap();
    assert_eq!(rig::rdt::records(&b).unwrap().count(), 3);
    assert!(rig::rdt::RdtRequest::decode(&std::fs::read(corpus.join("rdt/start")).unwrap()).is_ok());
}
