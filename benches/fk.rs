//! Forward kinematics of the 10-DoF summit_franka chain (virtual x/y/yaw base + Panda on the
//! Summit XL), all link poses: single configuration (f64), batched structure-of-arrays chunks
//! (f32 and f64, one thread), and the parallel entry point. pinocchio is timed in the same run
//! through `benches/pinocchio_fk.py` when python3 can import it.
//!
//! Targets (issue 3): batched f32 FK <= 50 ns per configuration; single FK faster than
//! pinocchio's (1.0-1.2 us measured here earlier).

use automoma::model::akr::mobile_base;
use automoma::model::fk::BatchFk;
use automoma::model::robot::Robot;
use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use std::hint::black_box;
use std::path::Path;

fn chain() -> automoma::model::kinematics::Model {
    let r = Robot::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/robots/summit_franka.toml")).unwrap();
    mobile_base(&r.planned).unwrap()
}

fn configs(m: &automoma::model::kinematics::Model, n: usize) -> Vec<f64> {
    let mut seed = 1u64;
    let mut next = || {
        seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        ((seed >> 11) as f64) / ((1u64 << 53) as f64)
    };
    (0..n)
        .flat_map(|_| {
            m.active
                .iter()
                .map(|&j| {
                    let jt = &m.joints[j];
                    let (lo, hi) = if jt.upper - jt.lower < 10.0 { (jt.lower, jt.upper) } else { (-2.0, 2.0) };
                    lo + (hi - lo) * next()
                })
                .collect::<Vec<_>>()
        })
        .collect()
}

fn pinocchio_reference(m: &automoma::model::kinematics::Model) {
    let dir = tempfile::tempdir().unwrap();
    let urdf = dir.path().join("chain.urdf");
    std::fs::write(&urdf, m.to_urdf(&|p: &Path| p.display().to_string())).unwrap();
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("benches/pinocchio_fk.py");
    match std::process::Command::new("python3").arg(&script).arg(&urdf).arg("panda_hand_tcp").output() {
        Ok(o) if o.status.success() => {
            eprintln!("pinocchio (same machine, same run): {}", String::from_utf8_lossy(&o.stdout).trim())
        }
        Ok(o) => {
            eprintln!("pinocchio not measured: {}", String::from_utf8_lossy(&o.stderr).lines().last().unwrap_or(""))
        }
        Err(e) => eprintln!("pinocchio not measured: {e}"),
    }
}

fn bench(c: &mut Criterion) {
    let m = chain();
    assert_eq!(m.dof(), 10);
    eprintln!("summit_franka chain: {} DoF, {} links", m.dof(), m.links.len());
    pinocchio_reference(&m);

    let q1 = configs(&m, 1);
    let mut g = c.benchmark_group("fk_summit_franka");
    g.throughput(Throughput::Elements(1));
    g.bench_function("single_f64_all_links", |b| b.iter(|| black_box(m.fk_unchecked(black_box(&q1)))));
    let k1 = BatchFk::<f64>::new(&m);
    let mut one = vec![[0.0f64; 12]; m.links.len()];
    g.bench_function("single_f64_all_links_flat", |b| b.iter(|| k1.fk_single(black_box(&q1), &mut one)));
    let tcp = m.link("panda_hand_tcp").unwrap();
    g.bench_function("single_f64_jacobian_tcp", |b| b.iter(|| black_box(m.jacobian(black_box(&q1), tcp).unwrap())));

    for n in [256usize, 1024] {
        let aos = configs(&m, n);
        let f64k = BatchFk::<f64>::new(&m);
        let f32k = BatchFk::<f32>::new(&m);
        let q64 = f64k.pack(&aos);
        let q32 = f32k.pack(&aos.iter().map(|&x| x as f32).collect::<Vec<_>>());
        let mut p64 = vec![0.0f64; f64k.pose_len(n)];
        let mut p32 = vec![0.0f32; f32k.pose_len(n)];
        g.throughput(Throughput::Elements(n as u64));
        g.bench_with_input(BenchmarkId::new("batch_f32_1_thread", n), &n, |b, _| {
            b.iter(|| f32k.fk(black_box(&q32), &mut p32))
        });
        g.bench_with_input(BenchmarkId::new("batch_f64_1_thread", n), &n, |b, _| {
            b.iter(|| f64k.fk(black_box(&q64), &mut p64))
        });
        let mut jac = vec![0.0f32; BatchFk::<f32>::blocks(n) * 6 * m.dof() * automoma::model::fk::LANES];
        f32k.fk(&q32, &mut p32);
        g.bench_with_input(BenchmarkId::new("batch_f32_jacobian_tcp", n), &n, |b, _| {
            b.iter(|| f32k.jacobian(black_box(&p32), tcp, &mut jac))
        });
    }
    let n = 16384;
    let aos32: Vec<f32> = configs(&m, n).into_iter().map(|x| x as f32).collect();
    let k32 = BatchFk::<f32>::new(&m);
    g.throughput(Throughput::Elements(n as u64));
    g.bench_function("fk_many_f32_rayon_16384", |b| b.iter(|| black_box(k32.fk_many(black_box(&aos32)))));
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
