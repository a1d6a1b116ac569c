//! The `mrgnet` command line. Everything here is argument parsing and printing; the work is in
//! the library.

use std::process::ExitCode;

use clap::{Parser, Subcommand};
use mrgnet::gpu::context::list_adapters;
use mrgnet::{Context, ContextOptions};

#[derive(Parser)]
#[command(
    name = "mrgnet",
    version,
    about = "MRG-Net surgical gesture recognition on WebGPU compute shaders"
)]
struct Cli {
    /// Use the adapter whose name contains NAME (case-insensitive); `mrgnet info` lists them.
    #[arg(long, global = true, env = "MRGNET_ADAPTER", value_name = "NAME")]
    adapter: Option<String>,
    /// Restrict to one backend: vulkan, gl, metal or dx12.
    #[arg(long, global = true, env = "MRGNET_BACKEND", value_name = "BACKEND")]
    backend: Option<String>,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// List every adapter with its backend, type, driver and the limits that matter, and say
    /// which one mrgnet would use.
    Info,
    /// Benchmarks on the chosen adapter.
    Bench {
        #[command(subcommand)]
        what: BenchWhat,
    },
}

#[derive(Subcommand)]
enum BenchWhat {
    /// GFLOP/s of each kernel family on one MRG-Net-sized shape (median of --runs).
    Kernels {
        #[arg(long, default_value_t = 5)]
        runs: usize,
    },
}

fn options(cli: &Cli) -> ContextOptions {
    let clean = |v: &Option<String>| v.clone().filter(|s| !s.trim().is_empty());
    ContextOptions {
        adapter: clean(&cli.adapter),
        backend: clean(&cli.backend),
        max_storage_binding: None,
    }
}

fn mib(v: u64) -> String {
    format!("{:.0} MiB", v as f64 / (1024.0 * 1024.0))
}

fn info(opts: &ContextOptions) -> mrgnet::Result<()> {
    let adapters = list_adapters(opts)?;
    if adapters.is_empty() {
        return Err(mrgnet::Error::NoAdapter {
            backends: opts.backend.clone().unwrap_or_else(|| "all".into()),
        });
    }
    for (i, a) in adapters.iter().enumerate() {
        let l = &a.limits;
        println!("[{i}] {}", a.info.name);
        println!(
            "    backend {:?}, type {:?}, driver {} {}",
            a.info.backend, a.info.device_type, a.info.driver, a.info.driver_info
        );
        println!(
            "    max storage binding {}, max buffer {}",
            mib(l.max_storage_buffer_binding_size),
            mib(l.max_buffer_size)
        );
        println!(
            "    workgroup: size {}x{}x{}, {} invocations, {} KiB shared, {} groups per dimension",
            l.max_compute_workgroup_size_x,
            l.max_compute_workgroup_size_y,
            l.max_compute_workgroup_size_z,
            l.max_compute_invocations_per_workgroup,
            l.max_compute_workgroup_storage_size / 1024,
            l.max_compute_workgroups_per_dimension
        );
        println!(
            "    storage buffers per stage {}",
            l.max_storage_buffers_per_shader_stage
        );
    }
    let ctx = Context::new(opts)?;
    println!("mrgnet would be {}", ctx.describe());
    Ok(())
}

fn bench_kernels(opts: &ContextOptions, runs: usize) -> mrgnet::Result<()> {
    let ctx = Context::new(opts)?;
    eprintln!("{}", ctx.describe());
    let rows = mrgnet::bench::bench_kernels(&ctx, runs, |f| eprintln!("  timing {f} ..."))?;
    println!(
        "adapter: {} ({:?})",
        ctx.adapter.info.name, ctx.adapter.info.backend
    );
    println!(
        "{:<16} {:<36} {:>10} {:>10} {:>18} {:>9}",
        "kernel", "shape", "MFLOP", "median ms", "min..max ms", "GFLOP/s"
    );
    for r in &rows {
        println!(
            "{:<16} {:<36} {:>10.1} {:>10.2} {:>18} {:>9.3}",
            r.family,
            r.shape,
            r.flops as f64 / 1e6,
            r.median_ms,
            format!("{:.2}..{:.2}", r.min_ms, r.max_ms),
            r.gflops()
        );
    }
    Ok(())
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let opts = options(&cli);
    let result = match &cli.command {
        Command::Info => info(&opts),
        Command::Bench {
            what: BenchWhat::Kernels { runs },
        } => bench_kernels(&opts, *runs),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}
