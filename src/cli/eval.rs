//! `mrgnet eval`: many trials scored, as a table.

use std::time::Instant;

use mrgnet::io::jigsaws::Dataset;
use mrgnet::io::outputs::{check_outputs, prepare_file, write_file, Read};
use mrgnet::report::evaluate;
use mrgnet::{ContextOptions, Error, Result};

use crate::args::EvalArgs;
use crate::common::{progress, session};

pub fn eval_cmd(opts: &ContextOptions, a: &EvalArgs) -> Result<()> {
    if let Some(p) = &a.csv {
        // Checked before any trial runs, so a bad path does not waste the evaluation.
        check_outputs(
            std::slice::from_ref(p),
            &[Read::File(&a.model.weights), Read::Folder(&a.data.data)],
        )?;
        prepare_file(p)?;
    }
    let ds = Dataset::open(&a.data.data, &a.data.task)?;
    let s = session(opts, &a.model.weights, "--weights")?;
    let jobs = ds.eval_jobs(&s.meta, a.split, a.all)?;
    let start = Instant::now();
    let (table, stopped) = evaluate(&s, &ds, jobs, a.fail_fast, progress);
    say_part!("{}", table.text());
    say!(
        "{} trials scored, {} skipped, in {:.1} s on {}",
        table.rows.len(),
        table.skipped.len(),
        start.elapsed().as_secs_f64(),
        s.ctx().adapter.label()
    );
    for (name, why) in &table.skipped {
        say!("skipped {name}: {why}");
    }
    if let Some(p) = &a.csv {
        write_file(p, &table.csv())?;
        say!("wrote {}", p.display());
    }
    if let Some(e) = stopped {
        return Err(e);
    }
    if table.rows.is_empty() {
        return Err(Error::usage("no trial could be scored"));
    }
    Ok(())
}
