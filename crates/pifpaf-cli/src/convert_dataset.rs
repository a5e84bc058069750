//! `pifpaf convert-animalpose` and `pifpaf convert-apollo`: the raw Animal-Pose and ApolloCar3D
//! downloads as the COCO keypoint files `pifpaf train --dataset animal / apollo-24 / apollo-66`
//! reads (openpifpaf's `voc_to_coco.py` and `apollo_to_coco.py`).

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use indicatif::{ProgressBar, ProgressStyle};
use pifpaf::dataset::convert::{AnnotationRecord, ImageRecord, animalpose, apollo, write_json};

/// Convert the Animal-Pose originals (VOC2011 images and the new part-2 images, one XML file
/// per animal) into `annotations/animal_keypoints_20_{train,val}.json`, copying the images
/// into `images/{train,val}/`.
#[derive(Debug, clap::Args)]
pub struct AnimalPoseArgs {
    /// The raw dataset directory (with TrainVal/, PASCAL2011_animal_annotation/,
    /// animalpose_image_part2/, animalpose_anno2/).
    #[arg(long, default_value = "data-animalpose")]
    dir_data: PathBuf,
    /// Where to write images/ and annotations/ (both must be empty or missing).
    #[arg(long, default_value = "data-animalpose")]
    dir_out: PathBuf,
    /// The train split list: openpifpaf's plugins/animalpose/scripts/train.txt.
    #[arg(long)]
    train_list: PathBuf,
    /// The val split list: openpifpaf's plugins/animalpose/scripts/val.txt.
    #[arg(long)]
    val_list: PathBuf,
    /// Only the first 50 images of each split (files named animal_keypoints_20_sample_*).
    #[arg(long)]
    sample: bool,
}

/// Convert ApolloCar3D's per-car keypoint text files and ignore masks into
/// `annotations/apollo_keypoints_{24,66}_{train,val}.json`.
#[derive(Debug, clap::Args)]
pub struct ApolloArgs {
    /// The raw training directory (with images/, keypoints/, ignore_mask/, split/).
    #[arg(long, default_value = "data-apollocar3d/train")]
    dir_data: PathBuf,
    /// Where to write annotations/ (and images/ with --split-images).
    #[arg(long, default_value = "data-apollocar3d")]
    dir_out: PathBuf,
    /// Only the first 50 images of each split (files named apollo_keypoints_*_sample_*).
    #[arg(long)]
    sample: bool,
    /// Copy the images into images/{train,val}/ (which must be empty), as training expects.
    #[arg(long)]
    split_images: bool,
}

fn progress_bar(quiet: bool, phase: &str, len: usize) -> Result<ProgressBar> {
    Ok(match quiet {
        true => ProgressBar::hidden(),
        false => ProgressBar::new(len as u64).with_style(ProgressStyle::with_template(&format!(
            "{phase} {{bar:40}} {{pos}}/{{len}} images, {{per_sec}}, {{eta}} left"
        ))?),
    })
}

/// Creates `dir` and fails unless it is empty (the scripts' "avoid duplicates" asserts).
fn empty_dir(dir: &Path) -> Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let mut listing = std::fs::read_dir(dir).with_context(|| format!("cannot read {}", dir.display()))?;
    if listing.next().is_some() {
        bail!("{} is not empty (remove it to avoid duplicates)", dir.display());
    }
    Ok(())
}

fn copy_into(image: &Path, dir: &Path) -> Result<()> {
    let target = dir.join(image.file_name().unwrap_or_default());
    std::fs::copy(image, &target)
        .with_context(|| format!("cannot copy {} to {}", image.display(), target.display()))?;
    Ok(())
}

fn report(quiet: bool, path: &Path, images: &[ImageRecord], annotations: &[AnnotationRecord]) {
    if !quiet {
        let people = annotations.iter().filter(|a| a.iscrowd == 0).count();
        eprintln!("wrote {} ({people} instances over {} images)", path.display(), images.len());
    }
}

pub fn run_animalpose(args: &AnimalPoseArgs, quiet: bool) -> Result<()> {
    let splits = animalpose::split_entries(&args.dir_data, &args.train_list, &args.val_list)?;
    let (image_dir, annotation_dir) = (args.dir_out.join("images"), args.dir_out.join("annotations"));
    empty_dir(&image_dir)?;
    empty_dir(&annotation_dir)?;
    for (phase, entries) in &splits {
        let entries = &entries[..entries.len().min(if args.sample { 50 } else { usize::MAX })];
        let phase_dir = image_dir.join(phase);
        std::fs::create_dir_all(&phase_dir).with_context(|| format!("cannot create {}", phase_dir.display()))?;
        let progress = progress_bar(quiet, phase, entries.len())?;
        let (mut images, mut annotations) = (Vec::new(), Vec::new());
        for entry in entries {
            images.push(animalpose::image_record(entry)?);
            for xml in &entry.annotations {
                annotations.push(animalpose::annotation(xml, entry.id)?);
            }
            copy_into(&entry.image, &phase_dir)?;
            progress.inc(1);
        }
        progress.finish_and_clear();
        let path = annotation_dir.join(animalpose::output_name(phase, args.sample));
        report(quiet, &path, &images, &annotations);
        write_json(&path, &animalpose::coco_file(images, annotations))?;
    }
    Ok(())
}

pub fn run_apollo(args: &ApolloArgs, quiet: bool) -> Result<()> {
    let dataset = apollo::Apollo::open(&args.dir_data)?;
    let splits = dataset.split_entries()?;
    let annotation_dir = args.dir_out.join("annotations");
    std::fs::create_dir_all(&annotation_dir).with_context(|| format!("cannot create {}", annotation_dir.display()))?;
    for (phase, entries) in &splits {
        let entries = &entries[..entries.len().min(if args.sample { 50 } else { usize::MAX })];
        let phase_dir = args.dir_out.join("images").join(phase);
        if args.split_images {
            empty_dir(&phase_dir)?;
        }
        let progress = progress_bar(quiet, phase, entries.len())?;
        let (mut images, mut annotations_24, mut annotations_66) = (Vec::new(), Vec::new(), Vec::new());
        for entry in entries {
            let (image, [car_24, car_66]) = dataset.convert(entry)?;
            images.push(image);
            annotations_24.extend(car_24);
            annotations_66.extend(car_66);
            if args.split_images {
                copy_into(&entry.image, &phase_dir)?;
            }
            progress.inc(1);
        }
        progress.finish_and_clear();
        for (n_keypoints, annotations) in [(24, annotations_24), (66, annotations_66)] {
            let path = annotation_dir.join(apollo::output_name(n_keypoints, phase, args.sample));
            report(quiet, &path, &images, &annotations);
            write_json(&path, &apollo::coco_file(n_keypoints, images.clone(), annotations))?;
        }
    }
    Ok(())
}
