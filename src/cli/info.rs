//! `mrgnet info`: the adapters, and which one mrgnet takes.

use mrgnet::gpu::context::list_adapters;
use mrgnet::{Context, ContextOptions, Error, Result};

fn mib(v: u64) -> String {
    format!("{:.0} MiB", v as f64 / (1024.0 * 1024.0))
}

pub fn info(opts: &ContextOptions) -> Result<()> {
    let adapters = list_adapters(opts)?;
    if adapters.is_empty() {
        return Err(Error::NoAdapter {
            backends: opts.backend.clone().unwrap_or_else(|| "all".into()),
        });
    }
    for (i, a) in adapters.iter().enumerate() {
        let l = &a.limits;
        say!("[{i}] {}", a.info.name);
        say!(
            "    backend {:?}, type {:?}, driver {} {}",
            a.info.backend,
            a.info.device_type,
            a.info.driver,
            a.info.driver_info
        );
        say!(
            "    max storage binding {}, max buffer {}",
            mib(l.max_storage_buffer_binding_size),
            mib(l.max_buffer_size)
        );
        say!(
            "    workgroup: size {}x{}x{}, {} invocations, {} KiB shared, {} groups per dimension",
            l.max_compute_workgroup_size_x,
            l.max_compute_workgroup_size_y,
            l.max_compute_workgroup_size_z,
            l.max_compute_invocations_per_workgroup,
            l.max_compute_workgroup_storage_size / 1024,
            l.max_compute_workgroups_per_dimension
        );
        say!(
            "    storage buffers per stage {}",
            l.max_storage_buffers_per_shader_stage
        );
    }
    let ctx = Context::new(opts)?;
    say!("mrgnet would be {}", ctx.describe());
    Ok(())
}
