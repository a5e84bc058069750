//! `pifpaf devices`: the devices this build can run networks on, on this machine.

use anyhow::Result;
use pifpaf_nn::DeviceName;

/// List the devices for `--device`: the CPU, then each adapter of the GPU backends built in.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Print one JSON object per device (`name`, `description`, `gpu`, `auto`).
    #[arg(long)]
    json: bool,
}

pub fn run(args: &Args) -> Result<()> {
    let available = DeviceName::available();
    let auto = DeviceName::auto_of(&available);
    for device in &available {
        let is_auto = device.name == auto;
        if args.json {
            let json = serde_json::json!({
                "name": device.name.to_string(),
                "description": device.description,
                "gpu": device.gpu,
                "auto": is_auto,
            });
            println!("{json}");
        } else {
            let kind = if device.gpu { "GPU" } else { "no GPU" };
            let auto = if is_auto { ", what auto picks" } else { "" };
            println!("{:<10} {} ({kind}{auto})", device.name.to_string(), device.description);
        }
    }
    Ok(())
}
