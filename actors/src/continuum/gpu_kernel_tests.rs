//! Tests of [`super`] that need no GPU: the kernel's source, compiled as C++ by the machine's
//! `c++` and run row by row, predicts what the CPU path predicts, for every model kind and
//! solver; and (with the `cuda` feature, where NVRTC loads) the same source compiles as CUDA.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::Mutex;

use super::{KernelInputs, SOURCE};
use crate::continuum::model::tests::random_weights;
use crate::continuum::model::{ForwardModel, ModelKind, ModelSpec, Weights};
use crate::continuum::solver::Method;

/// Calls `predict_row` for every row; the protocol is little-endian on stdin/stdout:
/// rows, meta length, meta, params length, params, norm[12], x, u → out.
const HARNESS: &str = r#"
#include <cstdio>
#include <cstdint>
#include <cstdlib>
#include <vector>
#include "predict.cu"

template <class T> static std::vector<T> read(size_t n) {
    std::vector<T> v(n);
    if (n && fread(v.data(), sizeof(T), n, stdin) != n) { fprintf(stderr, "short input\n"); std::exit(2); }
    return v;
}

int main() {
    const int rows = read<int32_t>(1)[0];
    const auto meta = read<int32_t>(read<int32_t>(1)[0]);
    const auto params = read<float>(read<int32_t>(1)[0]);
    const auto norm = read<float>(12);
    const auto x = read<float>(3 * rows), u = read<float>(3 * rows);
    std::vector<float> out(3 * rows);
    for (int r = 0; r < rows; ++r)
        predict_row(meta.data(), params.data(), norm.data(), x.data(), u.data(), out.data(), r);
    fwrite(out.data(), sizeof(float), out.size(), stdout);
    return 0;
}
"#;

/// Builds the harness for `inputs`' array sizes (once per size and test binary), with the
/// address and undefined-behaviour sanitizers: an array sized too small for the model, or any
/// other out-of-bounds access, aborts the run instead of passing by luck.
fn harness(inputs: &KernelInputs) -> PathBuf {
    static BUILT: Mutex<Vec<([String; 2], PathBuf)>> = Mutex::new(Vec::new());
    let defines = inputs.defines();
    let mut built = BUILT.lock().expect("harness lock");
    if let Some((_, exe)) = built.iter().find(|(d, _)| *d == defines) {
        return exe.clone();
    }
    let dir = std::env::temp_dir().join(format!("continuum-kernel-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    std::fs::write(dir.join("predict.cu"), SOURCE).expect("write source");
    std::fs::write(dir.join("harness.cpp"), HARNESS).expect("write harness");
    let exe = dir.join(format!("harness-{}", built.len()));
    let status = Command::new(std::env::var("CXX").unwrap_or_else(|_| "c++".into()))
        .args(["-O1", "-std=c++17", "-fsanitize=address,undefined"])
        .args(["-fno-sanitize-recover=all", "-Wall", "-Werror"])
        .args(&defines)
        .arg("-o")
        .arg(&exe)
        .arg(dir.join("harness.cpp"))
        .status()
        .expect("a C++ compiler (`c++`, or $CXX) to build the kernel's CPU harness");
    assert!(status.success(), "the kernel source did not compile as C++");
    built.push((defines, exe.clone()));
    exe
}

fn run_kernel(exe: &Path, inputs: &KernelInputs, x: &[f32], u: &[f32]) -> Vec<f32> {
    let rows = u.len() / 3;
    let mut bytes = Vec::new();
    let put_i = |v: i32, b: &mut Vec<u8>| b.extend_from_slice(&v.to_le_bytes());
    put_i(rows as i32, &mut bytes);
    put_i(inputs.meta.len() as i32, &mut bytes);
    for m in &inputs.meta {
        put_i(*m, &mut bytes);
    }
    put_i(inputs.params.len() as i32, &mut bytes);
    let floats = inputs.params.iter().chain(&inputs.norm).chain(x).chain(u);
    bytes.extend(floats.flat_map(|f| f.to_le_bytes()));
    let mut child = Command::new(exe)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .spawn()
        .expect("run harness");
    child
        .stdin
        .take()
        .expect("stdin")
        .write_all(&bytes)
        .expect("feed harness");
    let out = child.wait_with_output().expect("harness output");
    assert!(out.status.success(), "harness failed");
    out.stdout
        .chunks_exact(4)
        .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
        .collect()
}

/// Inputs over the demonstration box and beyond (rods ±6 mm, extension 0–40 mm), tips near the
/// robot's.
fn rows(n: usize) -> (Vec<f32>, Vec<f32>) {
    let mut x = Vec::new();
    let mut u = Vec::new();
    for r in 0..n {
        let t = r as f32 / n as f32;
        u.extend([0.006 * (7.0 * t).sin(), 0.006 * (5.0 * t).cos(), 0.04 * t]);
        x.extend([0.02 * (3.0 * t).sin(), 0.02 * t - 0.01, 0.1 + 0.02 * t]);
    }
    (x, u)
}

fn specs() -> Vec<ModelSpec> {
    let mut v = Vec::new();
    for (method, steps) in [(Method::Abm4, 4), (Method::Abm4, 6), (Method::Rk4, 2)] {
        v.push(ModelSpec {
            method,
            steps,
            ..ModelSpec::paper(ModelKind::Anode)
        });
    }
    v.push(ModelSpec::paper(ModelKind::Node));
    v.push(ModelSpec::paper(ModelKind::Mlp));
    v.push(ModelSpec::paper(ModelKind::Narx));
    v
}

/// The largest difference between the kernel's tips and the CPU path's, m.
fn largest_difference(w: &Weights, kernel_weights: &Weights) -> f32 {
    let (x, u) = rows(96);
    let mut cpu = vec![0.0f32; u.len()];
    ForwardModel::new(w)
        .expect("model")
        .predict(&x, &u, &mut cpu);
    let inputs = KernelInputs::new(kernel_weights).expect("pack");
    let gpu = run_kernel(&harness(&inputs), &inputs, &x, &u);
    assert_eq!(gpu.len(), cpu.len());
    cpu.iter()
        .zip(&gpu)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f32::max)
}

#[test]
fn the_kernel_predicts_what_the_cpu_path_predicts() {
    for (i, spec) in specs().iter().enumerate() {
        let w = random_weights(spec, 40 + i as u64);
        let d = largest_difference(&w, &w);
        // The two differ only in rounding (fused multiply–adds in another order, expm1 against
        // the CPU's exp): a few f32 steps of a 0.1 m tip (7.5 nm each) at most.
        assert!(d < 5e-8, "{:?} {:?}: {d:e} m", spec.kind, spec.method);
        // And the comparison sees a wrong model: other weights differ by millimetres.
        let other = random_weights(spec, 90 + i as u64);
        let wrong = largest_difference(&w, &other);
        assert!(
            wrong > 1e-4,
            "{:?}: other weights gave {wrong:e} m",
            spec.kind
        );
    }
}

#[test]
fn packing_names_a_missing_tensor() {
    let mut w = random_weights(&ModelSpec::paper(ModelKind::Mlp), 3);
    w.tensors.remove("net.2.bias");
    let e = KernelInputs::new(&w).expect_err("missing tensor");
    assert!(e.to_string().contains("net.2.bias"), "{e}");
}

/// With the feature, NVRTC (where it loads) compiles the source for the paper's ANODE; the PTX
/// holds the kernel. `CONTINUUM_REQUIRE_NVRTC=1` (CI) makes a missing NVRTC a failure.
#[cfg(feature = "cuda")]
#[test]
fn nvrtc_compiles_the_kernel() {
    let inputs =
        KernelInputs::new(&random_weights(&ModelSpec::paper(ModelKind::Anode), 1)).expect("pack");
    match super::compile(&inputs) {
        Ok(ptx) => assert!(ptx.to_src().contains(".entry continuum_predict")),
        Err(super::GpuError::Library(what))
            if std::env::var_os("CONTINUUM_REQUIRE_NVRTC").is_none() =>
        {
            eprintln!("skipped: {what} not found");
        }
        Err(e) => panic!("{e}"),
    }
}

/// With the feature, NVRTC (where it loads) compiles the source to machine code for the GPUs
/// of the paper's time and of now (Ampere, Hopper): ELF images that hold the kernel; an
/// architecture NVRTC does not know is an error that names it. `CONTINUUM_REQUIRE_NVRTC=1`
/// makes a missing NVRTC a failure.
#[cfg(feature = "cuda")]
#[test]
fn nvrtc_compiles_the_kernel_to_machine_code() {
    let inputs =
        KernelInputs::new(&random_weights(&ModelSpec::paper(ModelKind::Anode), 1)).expect("pack");
    for arch in [(8, 0), (9, 0)] {
        match super::compile_cubin(&inputs, arch) {
            Ok(cubin) => {
                assert_eq!(&cubin[..4], b"\x7fELF", "{arch:?}");
                assert!(
                    cubin
                        .windows(super::KERNEL.len())
                        .any(|w| w == super::KERNEL.as_bytes()),
                    "{arch:?}: no kernel in the image"
                );
            }
            Err(super::GpuError::Library(what))
                if std::env::var_os("CONTINUUM_REQUIRE_NVRTC").is_none() =>
            {
                eprintln!("skipped: {what} not found");
                return;
            }
            Err(e) => panic!("{arch:?}: {e}"),
        }
    }
    let e = super::compile_cubin(&inputs, (1, 0)).expect_err("no such GPU");
    assert!(e.to_string().contains("sm_10"), "{e}");
}

/// On a machine with a GPU: the model on the GPU predicts what the CPU path predicts.
#[cfg(feature = "cuda")]
#[test]
fn on_a_gpu_the_model_predicts_what_the_cpu_path_predicts() {
    if let Err(e) = super::probe() {
        eprintln!("skipped: {e}");
        return;
    }
    for (i, spec) in specs().iter().enumerate() {
        let w = random_weights(spec, 40 + i as u64);
        let (x, u) = rows(500);
        let mut cpu = vec![0.0f32; u.len()];
        ForwardModel::new(&w)
            .expect("model")
            .predict(&x, &u, &mut cpu);
        let mut on_gpu = ForwardModel::with_cuda(&w).expect("gpu model");
        assert!(on_gpu.on_gpu());
        let mut gpu = vec![0.0f32; u.len()];
        on_gpu.predict(&x, &u, &mut gpu);
        assert!(on_gpu.on_gpu(), "the GPU failed and was dropped");
        let d = cpu
            .iter()
            .zip(&gpu)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f32::max);
        assert!(d < 5e-8, "{:?}: {d:e} m", spec.kind);
    }
}
