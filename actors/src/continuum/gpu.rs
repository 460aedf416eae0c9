//! The forward models' batched predictions on an NVIDIA GPU (the `cuda` feature), for MPPI's
//! full rollouts: the paper ran its MPPI "fully parallel on a GPU".
//!
//! One CUDA C source, [`SOURCE`] (`predict.cu`), computes a row per thread with the arithmetic
//! of the CPU path ([`super::model::ForwardModel`]): the network, the ANODE's RK4 / ABM4 solve,
//! the normalisation. It is compiled at run time with NVRTC, sized for the model (`-DMAXW`,
//! `-DMAXS`), when the weights are built — off the control thread, in the hot swap. The CUDA
//! driver and NVRTC are loaded at run time (cudarc's `dynamic-loading`), so the feature builds
//! on machines without the CUDA toolkit and fails with a clear error, not at link time, where
//! there is no GPU.
//!
//! The packing of weights into the kernel's layout ([`KernelInputs`]) is always compiled: the
//! test suite runs the same source as C++ on the CPU against the CPU path, on machines without
//! a GPU (`gpu_kernel_tests.rs`).

use super::model::{ModelKind, Weights};
use super::solver::Method;
use crate::nn::WeightsError;

/// The kernel's source.
pub const SOURCE: &str = include_str!("predict.cu");

/// The kernel's name in [`SOURCE`].
pub const KERNEL: &str = "continuum_predict";

/// Batches smaller than this stay on the CPU (a Jacobian's six rows cost less there than a
/// kernel launch and two copies).
pub const MIN_ROWS: usize = 64;

/// A model's weights in the kernel's layout (see the comment at the top of [`SOURCE`]).
#[derive(Clone, Debug, PartialEq)]
pub struct KernelInputs {
    /// `[kind, method, steps, layers, dims…]`.
    pub meta: Vec<i32>,
    /// Per layer: weight `[out][in]`, then bias.
    pub params: Vec<f32>,
    /// `u_offset, u_scale, x_offset, x_scale`.
    pub norm: [f32; 12],
    /// Widest layer (`-DMAXW`).
    pub max_width: usize,
    /// ODE state width, at least 3 (`-DMAXS`).
    pub max_state: usize,
}

impl KernelInputs {
    /// Packs `weights` (already checked by [`Weights::from_safetensors`] or built by training).
    pub fn new(weights: &Weights) -> Result<Self, WeightsError> {
        let spec = &weights.spec;
        let shape = spec.shape();
        let layers = shape.layers();
        let kind = match spec.kind {
            ModelKind::Anode | ModelKind::Node => 0,
            ModelKind::Mlp => 1,
            ModelKind::Narx => 2,
        };
        let method = match spec.method {
            Method::Rk4 => 0,
            Method::Abm4 => 1,
        };
        let mut meta = vec![kind, method, spec.steps as i32, layers.len() as i32];
        meta.push(shape.input() as i32);
        meta.extend(layers.iter().map(|(_, o)| *o as i32));
        let mut params = Vec::new();
        for (k, (i, o)) in layers.iter().enumerate() {
            for (part, len) in [("weight", i * o), ("bias", *o)] {
                params.extend_from_slice(weights.tensor(&format!("net.{}.{part}", 2 * k), len)?);
            }
        }
        let n = weights.normalisation()?;
        let mut norm = [0.0f32; 12];
        for (j, v) in [
            &n.input.offset,
            &n.input.scale,
            &n.output.offset,
            &n.output.scale,
        ]
        .into_iter()
        .enumerate()
        {
            norm[3 * j..3 * j + 3].copy_from_slice(v);
        }
        let max_width = layers.iter().map(|(i, o)| (*i).max(*o)).max().unwrap_or(3);
        Ok(Self {
            meta,
            params,
            norm,
            max_width,
            max_state: spec.state_dim().max(3),
        })
    }

    /// The preprocessor definitions that size the kernel's arrays.
    pub fn defines(&self) -> [String; 2] {
        [
            format!("-DMAXW={}", self.max_width),
            format!("-DMAXS={}", self.max_state),
        ]
    }
}

#[cfg(feature = "cuda")]
pub use cuda::{CudaModel, GpuError, probe};

#[cfg(feature = "cuda")]
mod cuda {
    use std::sync::Arc;

    use cudarc::driver::{CudaContext, CudaFunction, CudaSlice, CudaStream, LaunchConfig};
    use cudarc::driver::{DriverError, PushKernelArg};
    use cudarc::nvrtc::{CompileError, CompileOptions, compile_ptx_with_opts};

    use super::{KERNEL, KernelInputs, SOURCE};
    use crate::continuum::model::{ModelKind, Weights};
    use crate::nn::WeightsError;

    /// Why the GPU cannot be used.
    #[derive(Debug, thiserror::Error)]
    pub enum GpuError {
        /// `libcuda` or `libnvrtc` is not where the loader looks.
        #[error(
            "{0} was not found (install the NVIDIA driver, or put the library's folder on \
             LD_LIBRARY_PATH)"
        )]
        Library(&'static str),
        /// The driver refused something.
        #[error("CUDA driver: {0}")]
        Driver(#[from] DriverError),
        /// NVRTC did not compile the kernel.
        #[error("NVRTC: {0}")]
        Compile(#[from] CompileError),
        /// NVRTC did not compile the kernel to machine code for `arch`.
        #[error("NVRTC ({arch}): {message}")]
        Nvrtc {
            /// The GPU architecture, `sm_XY`.
            arch: String,
            /// What failed, with NVRTC's log.
            message: String,
        },
        /// The weights do not pack.
        #[error(transparent)]
        Weights(#[from] WeightsError),
    }

    /// Checks that the driver and NVRTC load and that device 0 opens; returns its name.
    pub fn probe() -> Result<String, GpuError> {
        libraries()?;
        Ok(CudaContext::new(0)?.name()?)
    }

    fn libraries() -> Result<(), GpuError> {
        // SAFETY: only tries to open the shared library.
        if !unsafe { cudarc::driver::sys::is_culib_present() } {
            return Err(GpuError::Library("the CUDA driver library (libcuda.so)"));
        }
        nvrtc()
    }

    fn nvrtc() -> Result<(), GpuError> {
        // SAFETY: only tries to open the shared library.
        if !unsafe { cudarc::nvrtc::sys::is_culib_present() } {
            return Err(GpuError::Library("the NVRTC library (libnvrtc.so)"));
        }
        Ok(())
    }

    /// Compiles [`SOURCE`] for `inputs` to PTX (no GPU needed, only NVRTC), which the driver
    /// compiles for its GPU when the module loads. A driver older than the NVRTC cannot: PTX
    /// carries the NVRTC's ISA version.
    pub fn compile(inputs: &KernelInputs) -> Result<cudarc::nvrtc::Ptx, GpuError> {
        nvrtc()?;
        let opts = CompileOptions {
            options: inputs.defines().to_vec(),
            name: Some("predict.cu".into()),
            ..Default::default()
        };
        Ok(compile_ptx_with_opts(SOURCE, opts)?)
    }

    /// Compiles [`SOURCE`] for `inputs` to machine code (a CUBIN) for GPUs of compute
    /// capability `major.minor` (no GPU needed, only NVRTC). Unlike PTX it needs no compiler in
    /// the driver, so it loads under a driver older than the NVRTC, down to the first of its
    /// major version (CUDA's minor-version compatibility).
    pub fn compile_cubin(
        inputs: &KernelInputs,
        (major, minor): (i32, i32),
    ) -> Result<Vec<u8>, GpuError> {
        use cudarc::nvrtc::{result, sys};
        nvrtc()?;
        let arch = format!("sm_{major}{minor}");
        let fail = |what: &str, e: result::NvrtcError, log: &str| GpuError::Nvrtc {
            arch: arch.clone(),
            message: format!("{what}: {e}{log}"),
        };
        let src = std::ffi::CString::new(SOURCE).expect("the kernel source has no NUL");
        let program = Program(
            result::create_program(&src, Some(c"predict.cu")).map_err(|e| fail("create", e, ""))?,
        );
        let mut options = inputs.defines().to_vec();
        options.push(format!("--gpu-architecture={arch}"));
        // SAFETY: `program` is live until it drops, after its last use here; the buffers are
        // sized by NVRTC's own size queries.
        unsafe {
            if let Err(e) = result::compile_program(program.0, &options) {
                let log = result::get_program_log(program.0).unwrap_or_default();
                let log = std::ffi::CStr::from_ptr(log.as_ptr()).to_string_lossy();
                let log = log.trim_end();
                let log = if log.is_empty() {
                    String::new()
                } else {
                    format!("\n{log}")
                };
                return Err(fail("compile", e, &log));
            }
            let mut size = 0usize;
            sys::nvrtcGetCUBINSize(program.0, &mut size)
                .result()
                .map_err(|e| fail("CUBIN size", e, ""))?;
            let mut cubin = vec![0u8; size];
            sys::nvrtcGetCUBIN(program.0, cubin.as_mut_ptr().cast())
                .result()
                .map_err(|e| fail("CUBIN", e, ""))?;
            Ok(cubin)
        }
    }

    /// An NVRTC program, destroyed when dropped.
    struct Program(cudarc::nvrtc::sys::nvrtcProgram);

    impl Drop for Program {
        fn drop(&mut self) {
            // SAFETY: created by `create_program` and destroyed only here.
            let _ = unsafe { cudarc::nvrtc::result::destroy_program(self.0) };
        }
    }

    /// Loads the kernel for `ctx`'s GPU: machine code for its compute capability where this
    /// NVRTC knows it, else PTX for the driver to compile.
    fn load_kernel(
        ctx: &Arc<CudaContext>,
        inputs: &KernelInputs,
    ) -> Result<CudaFunction, GpuError> {
        let machine_code = ctx
            .compute_capability()
            .map_err(GpuError::from)
            .and_then(|cc| compile_cubin(inputs, cc))
            .and_then(|cubin| Ok(ctx.load_module(cudarc::nvrtc::Ptx::from_binary(cubin))?));
        let module = match machine_code {
            Ok(module) => module,
            Err(e) => {
                tracing::warn!("continuum kernel: no machine code for this GPU ({e}); loading PTX");
                ctx.load_module(compile(inputs)?)?
            }
        };
        Ok(module.load_function(KERNEL)?)
    }

    /// A model on the GPU with buffers for `capacity` rows (grown when a batch is larger).
    pub struct CudaModel {
        stream: Arc<CudaStream>,
        function: CudaFunction,
        narx: bool,
        meta: CudaSlice<i32>,
        params: CudaSlice<f32>,
        norm: CudaSlice<f32>,
        x: CudaSlice<f32>,
        u: CudaSlice<f32>,
        out: CudaSlice<f32>,
        zeros: Vec<f32>,
    }

    impl std::fmt::Debug for CudaModel {
        fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
            f.debug_struct("CudaModel").finish_non_exhaustive()
        }
    }

    /// Threads per block: few, so that 500 rows still spread over many multiprocessors (each
    /// thread holds a few kB of solver state).
    const BLOCK: u32 = 32;

    impl CudaModel {
        /// Compiles the kernel for `weights` and uploads them to device 0.
        pub fn new(weights: &Weights) -> Result<Self, GpuError> {
            libraries()?;
            let inputs = KernelInputs::new(weights)?;
            let ctx = CudaContext::new(0)?;
            let stream = ctx.default_stream();
            let function = load_kernel(&ctx, &inputs)?;
            let capacity = 3 * 512;
            Ok(Self {
                meta: stream.clone_htod(&inputs.meta)?,
                params: stream.clone_htod(&inputs.params)?,
                norm: stream.clone_htod(&inputs.norm)?,
                x: stream.alloc_zeros(capacity)?,
                u: stream.alloc_zeros(capacity)?,
                out: stream.alloc_zeros(capacity)?,
                narx: weights.spec.kind == ModelKind::Narx,
                zeros: Vec::new(),
                function,
                stream,
            })
        }

        /// The tips after inputs `u` (rows × 3) from tips `x` (read by the NARX only; missing
        /// rows count as zero, as on the CPU), into `out`.
        pub fn predict(&mut self, x: &[f32], u: &[f32], out: &mut [f32]) -> Result<(), GpuError> {
            let len = u.len() - u.len() % 3;
            let rows = len / 3;
            if rows == 0 {
                return Ok(());
            }
            if self.u.len() < len {
                self.x = self.stream.alloc_zeros(len)?;
                self.u = self.stream.alloc_zeros(len)?;
                self.out = self.stream.alloc_zeros(len)?;
            }
            self.stream
                .memcpy_htod(&u[..len], &mut self.u.slice_mut(..len))?;
            if self.narx {
                let given = x.len().min(len);
                self.stream
                    .memcpy_htod(&x[..given], &mut self.x.slice_mut(..given))?;
                if given < len {
                    self.zeros.resize(len - given, 0.0);
                    self.stream
                        .memcpy_htod(&self.zeros[..], &mut self.x.slice_mut(given..len))?;
                }
            }
            let n = rows as i32;
            let cfg = LaunchConfig {
                grid_dim: ((rows as u32).div_ceil(BLOCK), 1, 1),
                block_dim: (BLOCK, 1, 1),
                shared_mem_bytes: 0,
            };
            let mut launch = self.stream.launch_builder(&self.function);
            launch
                .arg(&self.meta)
                .arg(&self.params)
                .arg(&self.norm)
                .arg(&self.x)
                .arg(&self.u)
                .arg(&mut self.out)
                .arg(&n);
            // SAFETY: the arguments match `continuum_predict`'s signature in `predict.cu`, and
            // every buffer holds at least `rows` rows.
            unsafe { launch.launch(cfg) }?;
            self.stream
                .memcpy_dtoh(&self.out.slice(..len), &mut out[..len])?;
            self.stream.synchronize()?;
            Ok(())
        }
    }
}

#[cfg(feature = "cuda")]
pub use cuda::{compile, compile_cubin};

#[cfg(test)]
#[path = "gpu_kernel_tests.rs"]
mod tests;
