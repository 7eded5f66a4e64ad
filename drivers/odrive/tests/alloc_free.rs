//! The per-period paths of `iio` and `estimator` allocate nothing: reading records from the
//! character device (whole and split), calibration, and the estimator's updates.
//!
//! Its own test binary because it replaces the global allocator; only allocations of the
//! measuring thread while it measures are counted.

use balance_client::alloc_count::{allocations_in, CountingAllocator};
use balance_odrive::estimator::{
    Calibration, Estimator, EstimatorParams, ImuCalibration, TuningParams, WheelEncoder,
};
use balance_odrive::iio::{IioConfig, IioReader, ImuSample};
use std::ffi::CString;
use std::fs::{File, OpenOptions};
use std::io::Write;
use std::os::unix::ffi::OsStrExt;
use std::os::unix::fs::OpenOptionsExt;
use std::path::Path;

#[global_allocator]
static GLOBAL: CountingAllocator = CountingAllocator;

/// Reads every whole record the device holds into `samples`; how many there were.
fn read_into(reader: &mut IioReader, samples: &mut [ImuSample; 8]) -> usize {
    let mut got = 0;
    reader
        .read_available(&mut |s| {
            samples[got] = s;
            got += 1;
        })
        .unwrap();
    got
}

/// accel x,y,z and anglvel x,y,z as le:s16 at 0..12, timestamp at 16: 24-byte records.
fn record(k: i64) -> [u8; 24] {
    let mut r = [0u8; 24];
    let v: [i16; 6] = [10, -20, 16384, 3, -4, 5];
    for (i, x) in v.iter().enumerate() {
        r[2 * i..2 * i + 2].copy_from_slice(&x.to_le_bytes());
    }
    r[16..].copy_from_slice(&(1_000_000 * k).to_le_bytes());
    r
}

/// A device under `root` with the seven channels `record` lays out, its buffer a FIFO: the
/// reader opened on it and the writer that feeds it.
fn fake_device(root: &Path) -> (IioReader, File) {
    let dev = root.join("iio:device0");
    std::fs::create_dir_all(dev.join("scan_elements")).unwrap();
    for (i, name) in [
        "in_accel_x",
        "in_accel_y",
        "in_accel_z",
        "in_anglvel_x",
        "in_anglvel_y",
        "in_anglvel_z",
        "in_timestamp",
    ]
    .iter()
    .enumerate()
    {
        let ty = if i == 6 {
            "le:s64/64>>0"
        } else {
            "le:s16/16>>0"
        };
        std::fs::write(dev.join(format!("scan_elements/{name}_en")), "1").unwrap();
        std::fs::write(
            dev.join(format!("scan_elements/{name}_index")),
            i.to_string(),
        )
        .unwrap();
        std::fs::write(dev.join(format!("scan_elements/{name}_type")), ty).unwrap();
    }
    std::fs::write(dev.join("in_accel_scale"), "0.000598550").unwrap();
    std::fs::write(dev.join("in_anglvel_scale"), "0.000532632").unwrap();
    let fifo = root.join("fifo");
    let c = CString::new(fifo.as_os_str().as_bytes()).unwrap();
    // SAFETY: a valid NUL-terminated path.
    assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o600) }, 0);
    let reader = IioReader::open(&IioConfig {
        device_dir: dev,
        buffer_path: fifo.clone(),
        configure: false,
        buffer_length: 100,
    })
    .unwrap();
    let writer = OpenOptions::new()
        .write(true)
        .custom_flags(libc::O_NONBLOCK)
        .open(&fifo)
        .unwrap();
    (reader, writer)
}

#[test]
fn per_period_paths_do_not_allocate() {
    let root = std::env::temp_dir().join(format!("balance-odrive-alloc-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    let (mut reader, mut writer) = fake_device(&root);

    let cfg = EstimatorParams {
        imu_axes: ["+x", "+y", "+z"].map(String::from),
        imu_height_m: 0.12,
        wheel_radius_m: 0.05,
        track_m: 0.2,
        gear_ratio: 5.0,
        direction_left: -1.0,
        direction_right: 1.0,
        tuning: TuningParams::default(),
    }
    .validate()
    .unwrap();
    let mut cal = Calibration::new(&cfg);
    let mut est = Estimator::new(cfg, &ImuCalibration::NONE);
    let mut samples = [ImuSample::default(); 8];

    // The writes are prepared outside the measured closures: only the reader is measured.
    for k in 1..=300i64 {
        let r = record(k);
        if k % 3 == 0 {
            writer.write_all(&r[..11]).unwrap();
            let n = allocations_in(|| {
                read_into(&mut reader, &mut samples);
            });
            assert_eq!(n, 0, "split read {k}");
            writer.write_all(&r[11..]).unwrap();
        } else {
            writer.write_all(&r).unwrap();
        }
        let n = allocations_in(|| {
            let got = read_into(&mut reader, &mut samples);
            for s in &samples[..got] {
                cal.feed(s);
                est.update_imu(s);
            }
            let e = WheelEncoder {
                pos_turns: k as f64 * 1e-3,
                vel_turns_s: 1.0,
            };
            est.update_encoders(1_000_000 * k, e, e);
            let state = est.state();
            assert!(state.iter().all(|v| v.is_finite()));
            let _ = est.fresh(1_000_000 * k, 5_000_000);
            let _ = est.diagnostics();
        });
        assert_eq!(n, 0, "period {k}");
    }
    assert_eq!(reader.status().records, 300);
    let _ = std::fs::remove_dir_all(&root);
}
