//! The reader against a sysfs tree in a temporary directory and a FIFO standing in for
//! `/dev/iio:deviceN`.

use super::*;
use std::ffi::CString;
use std::io::Write;
use std::os::unix::ffi::OsStrExt;
use std::time::{Duration, Instant};

const ACCEL_SCALE: f64 = 0.000598550; // m/s² per LSB: ±16 g over s16
const GYRO_SCALE: f64 = 0.000532632; // rad/s per LSB: ±1000 °/s over s16

/// A fake device directory and FIFO, removed on drop.
struct Tree {
    root: PathBuf,
    dev: PathBuf,
    fifo: PathBuf,
}

impl Drop for Tree {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.root);
    }
}

impl Tree {
    fn new(name: &str) -> Self {
        let root =
            std::env::temp_dir().join(format!("balance-odrive-iio-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&root);
        let dev = root.join("iio:device0");
        std::fs::create_dir_all(dev.join("scan_elements")).unwrap();
        std::fs::create_dir_all(dev.join("buffer")).unwrap();
        let fifo = root.join("dev-iio:device0");
        let c = CString::new(fifo.as_os_str().as_bytes()).unwrap();
        // SAFETY: a valid NUL-terminated path; mkfifo only creates a file.
        assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o600) }, 0, "mkfifo");
        Self { root, dev, fifo }
    }

    fn file(&self, rel: &str, content: &str) {
        std::fs::write(self.dev.join(rel), content).unwrap();
    }

    fn read(&self, rel: &str) -> String {
        std::fs::read_to_string(self.dev.join(rel)).unwrap()
    }

    fn remove(&self, rel: &str) {
        std::fs::remove_file(self.dev.join(rel)).unwrap();
    }

    fn channel(&self, prefix: &str, index: u32, ty: &str, en: bool) {
        self.file(
            &format!("scan_elements/{prefix}_index"),
            &format!("{index}\n"),
        );
        self.file(&format!("scan_elements/{prefix}_type"), &format!("{ty}\n"));
        self.file(
            &format!("scan_elements/{prefix}_en"),
            if en { "1\n" } else { "0\n" },
        );
    }

    /// An inv_mpu6050-style single device with an ICM-42688's ranges: accel 0..2, a
    /// temperature channel at 3, anglvel 4..6, timestamp 7.
    fn icm42688_like(name: &str, en: bool) -> Self {
        let t = Self::new(name);
        for (i, a) in ["x", "y", "z"].iter().enumerate() {
            t.channel(&format!("in_accel_{a}"), i as u32, "le:s16/16>>0", en);
            t.channel(&format!("in_anglvel_{a}"), 4 + i as u32, "le:s16/16>>0", en);
        }
        t.channel("in_temp", 3, "le:s16/16>>0", true);
        t.channel("in_timestamp", 7, "le:s64/64>>0", en);
        t.file("in_accel_scale", "0.000598550\n");
        t.file("in_anglvel_scale", "0.000532632\n");
        t.file("buffer/enable", "0\n");
        t.file("buffer/length", "1\n");
        t.file("current_timestamp_clock", "realtime\n");
        t
    }

    fn config(&self, configure: bool) -> IioConfig {
        IioConfig {
            device_dir: self.dev.clone(),
            buffer_path: self.fifo.clone(),
            configure,
            buffer_length: 100,
        }
    }

    /// The write end, opened without blocking: the reader must already be open.
    fn writer(&self) -> File {
        OpenOptions::new()
            .write(true)
            .custom_flags(libc::O_NONBLOCK)
            .open(&self.fifo)
            .unwrap()
    }
}

/// The inverse of `ScanType::decode`, with `junk` in the bits outside the value.
fn put(ty: ScanType, value: i64, junk: u64, dst: &mut [u8]) {
    let bits = u32::from(ty.real_bits);
    let mask = if bits == 64 {
        u64::MAX
    } else {
        (1 << bits) - 1
    };
    let field_mask = mask << ty.shift;
    let storage_mask = if ty.storage_bits == 64 {
        u64::MAX
    } else {
        (1u64 << ty.storage_bits) - 1
    };
    let raw = (((value as u64) & mask) << ty.shift) | (junk & !field_mask & storage_mask);
    let n = ty.storage_bytes();
    for i in 0..n {
        let byte = (raw >> (8 * i)) as u8;
        if ty.big_endian {
            dst[n - 1 - i] = byte;
        } else {
            dst[i] = byte;
        }
    }
}

fn le16() -> ScanType {
    ScanType::parse("le:s16/16>>0").unwrap()
}

/// One record of the ICM-42688-like layout: accel 0,2,4; temp 6; gyro 8,10,12; pad; stamp 16.
fn icm_record(accel: [i16; 3], gyro: [i16; 3], stamp: i64) -> [u8; 24] {
    let mut r = [0xEEu8; 24]; // padding must be ignored, so make it visible
    for i in 0..3 {
        put(le16(), accel[i].into(), 0, &mut r[2 * i..]);
        put(le16(), gyro[i].into(), 0, &mut r[8 + 2 * i..]);
    }
    put(le16(), 2500, 0, &mut r[6..]);
    put(
        ScanType::parse("le:s64/64>>0").unwrap(),
        stamp,
        0,
        &mut r[16..],
    );
    r
}

fn collect(reader: &mut IioReader, want: usize) -> Vec<ImuSample> {
    let mut got = Vec::new();
    let deadline = Instant::now() + Duration::from_secs(10);
    while got.len() < want && Instant::now() < deadline {
        reader.read_available(&mut |s| got.push(s)).unwrap();
        std::thread::sleep(Duration::from_millis(1));
    }
    got
}

#[test]
fn parses_the_abi_type_strings() {
    let t = ScanType::parse("le:s16/16>>0\n").unwrap();
    assert_eq!(
        t,
        ScanType {
            big_endian: false,
            signed: true,
            real_bits: 16,
            storage_bits: 16,
            repeat: 1,
            shift: 0
        }
    );
    let t = ScanType::parse("be:s12/16>>4").unwrap();
    assert!(t.big_endian && t.signed);
    assert_eq!((t.real_bits, t.storage_bits, t.shift), (12, 16, 4));
    let t = ScanType::parse("le:s64/64>>0").unwrap();
    assert_eq!((t.real_bits, t.storage_bits), (64, 64));
    let t = ScanType::parse("le:u10/16X4>>6").unwrap();
    assert_eq!((t.repeat, t.element_bytes(), t.signed), (4, 8, false));
    for bad in [
        "le:s16/8>>0",
        "xx:s16/16>>0",
        "le:f32/32>>0",
        "le:s16/16",
        "le:s16/12>>0",
        "le:s0/16>>0",
        "le:s12/16>>5",
        "le:s16/16X0>>0",
        "le:s+16/16>>0",
        "",
    ] {
        assert_eq!(ScanType::parse(bad), None, "{bad:?}");
    }
}

#[test]
fn decodes_with_shift_mask_and_sign_extension() {
    let t = ScanType::parse("be:s12/16>>4").unwrap();
    let mut b = [0u8; 2];
    for v in [-2048, -1000, -1, 0, 1, 1000, 2047] {
        put(t, v, 0xF, &mut b); // junk in the four low bits
        assert_eq!(t.decode(&b), v);
    }
    // −1000 in 12 bits is 0xC18; shifted by 4 and big-endian: C1 8x.
    put(t, -1000, 0x5, &mut b);
    assert_eq!(b, [0xC1, 0x85]);
    let u = ScanType::parse("le:u12/16>>0").unwrap();
    assert_eq!(u.decode(&[0xFF, 0xFF]), 0xFFF);
    let s64 = ScanType::parse("le:s64/64>>0").unwrap();
    let mut b = [0u8; 8];
    put(s64, -5_000_000_000, 0, &mut b);
    assert_eq!(s64.decode(&b), -5_000_000_000);
}

#[test]
fn layout_aligns_each_element_and_pads_the_record() {
    let s16 = le16();
    let s64 = ScanType::parse("le:s64/64>>0").unwrap();
    let u8t = ScanType::parse("le:u8/8>>0").unwrap();
    let s32 = ScanType::parse("le:s32/32>>0").unwrap();
    let mut off = [0; 8];
    assert_eq!(record_layout(&[s16, s64, s16], &mut off), Some(24));
    assert_eq!(off[..3], [0, 8, 16]);
    assert_eq!(record_layout(&[s16, s16, s16], &mut off), Some(6));
    assert_eq!(record_layout(&[u8t, s32, u8t], &mut off), Some(12));
    assert_eq!(off[..3], [0, 4, 8]);
    let icm = [s16, s16, s16, s16, s16, s16, s16, s64];
    assert_eq!(record_layout(&icm, &mut off), Some(24));
    assert_eq!(off, [0, 2, 4, 6, 8, 10, 12, 16]);
    let three = ScanType::parse("le:s16/16X3>>0").unwrap();
    assert_eq!(record_layout(&[three], &mut off), None);
}

#[test]
fn reads_records_written_by_another_thread() {
    let tree = Tree::icm42688_like("thread", true);
    let mut reader = IioReader::open(&tree.config(false)).unwrap();
    assert_eq!(reader.record_bytes(), 24);
    assert!(!reader.stamps_monotonic());
    let fifo = tree.fifo.clone();
    let writer = std::thread::spawn(move || {
        let mut w = OpenOptions::new().write(true).open(fifo).unwrap();
        for k in 0..50i16 {
            let r = icm_record(
                [100 * k, -100 * k, 16384],
                [k, -k, i16::MIN + k],
                1_000_000 * i64::from(k) + 7,
            );
            w.write_all(&r).unwrap();
        }
    });
    let got = collect(&mut reader, 50);
    writer.join().unwrap();
    assert_eq!(got.len(), 50);
    for (k, s) in got.iter().enumerate() {
        let k = k as f64;
        assert_eq!(s.stamp_ns, 1_000_000 * k as i64 + 7);
        assert_eq!(
            s.accel_m_s2,
            [
                100.0 * k * ACCEL_SCALE,
                -100.0 * k * ACCEL_SCALE,
                16384.0 * ACCEL_SCALE
            ]
        );
        assert_eq!(
            s.gyro_rad_s,
            [k * GYRO_SCALE, -k * GYRO_SCALE, (-32768.0 + k) * GYRO_SCALE]
        );
    }
    let st = reader.status();
    assert_eq!((st.records, st.stamp_regressions), (50, 0));
    assert_eq!(st.last_stamp_ns, Some(49_000_007));
}

#[test]
fn a_record_split_across_writes_is_kept_until_whole() {
    let tree = Tree::icm42688_like("split", true);
    let mut reader = IioReader::open(&tree.config(false)).unwrap();
    let mut w = tree.writer();
    let a = icm_record([1, 2, 3], [4, 5, 6], 1000);
    let b = icm_record([7, 8, 9], [10, 11, 12], 2000);
    let mut got = Vec::new();
    w.write_all(&a[..10]).unwrap();
    assert_eq!(reader.read_available(&mut |s| got.push(s)), Ok(0));
    w.write_all(&a[10..]).unwrap();
    w.write_all(&b[..23]).unwrap();
    assert_eq!(reader.read_available(&mut |s| got.push(s)), Ok(1));
    w.write_all(&b[23..]).unwrap();
    assert_eq!(reader.read_available(&mut |s| got.push(s)), Ok(1));
    assert_eq!(got[0].stamp_ns, 1000);
    assert_eq!(got[1].stamp_ns, 2000);
    assert_eq!(got[1].gyro_rad_s[2], 12.0 * GYRO_SCALE);
    assert!(reader.status().writer_present);
}

#[test]
fn a_writer_leaving_is_reported_not_fatal() {
    let tree = Tree::icm42688_like("eof", true);
    let mut reader = IioReader::open(&tree.config(false)).unwrap();
    // No writer yet: a FIFO reads end-of-file.
    assert_eq!(reader.read_available(&mut |_| {}), Ok(0));
    assert!(!reader.status().writer_present);
    let mut w = tree.writer();
    w.write_all(&icm_record([0; 3], [0; 3], 5)).unwrap();
    w.write_all(&icm_record([0; 3], [0; 3], 6)[..7]).unwrap();
    drop(w);
    let mut n = 0;
    assert_eq!(reader.read_available(&mut |_| n += 1), Ok(1));
    let st = reader.status();
    assert!(!st.writer_present);
    assert_eq!(st.partial_records_dropped, 1);
    assert_eq!(st.last_stamp_ns, Some(5));
    // A writer coming back is read from a clean record boundary, with a stamp regression
    // counted (4 after 5).
    let mut w = tree.writer();
    w.write_all(&icm_record([0; 3], [0; 3], 4)).unwrap();
    assert_eq!(reader.read_available(&mut |_| n += 1), Ok(1));
    let st = reader.status();
    assert!(st.writer_present);
    assert_eq!((st.records, st.stamp_regressions), (2, 1));
}

#[test]
fn be_s12_channels_with_per_channel_scale_and_offset() {
    let tree = Tree::icm42688_like("be12", true);
    for (i, a) in ["x", "y", "z"].iter().enumerate() {
        tree.channel(&format!("in_accel_{a}"), i as u32, "be:s12/16>>4", true);
    }
    tree.file("in_accel_x_scale", "0.0383\n"); // 3.9 mg/LSB in m/s²
    tree.file("in_accel_offset", "-3\n");
    let mut reader = IioReader::open(&tree.config(false)).unwrap();
    let be12 = ScanType::parse("be:s12/16>>4").unwrap();
    let mut r = icm_record([0; 3], [0; 3], 42);
    put(be12, -1000, 0xA, &mut r[0..]);
    put(be12, 2047, 0xF, &mut r[2..]);
    put(be12, -2048, 0x1, &mut r[4..]);
    tree.writer().write_all(&r).unwrap();
    let got = collect(&mut reader, 1);
    let a = got[0].accel_m_s2;
    assert_eq!(a[0], (-1000.0 - 3.0) * 0.0383);
    assert_eq!(a[1], (2047.0 - 3.0) * ACCEL_SCALE);
    assert_eq!(a[2], (-2048.0 - 3.0) * ACCEL_SCALE);
}

#[test]
fn configure_enables_our_channels_and_the_buffer() {
    let tree = Tree::icm42688_like("configure", false);
    let reader = IioReader::open(&tree.config(true)).unwrap();
    for a in ["x", "y", "z"] {
        assert_eq!(tree.read(&format!("scan_elements/in_accel_{a}_en")), "1");
        assert_eq!(tree.read(&format!("scan_elements/in_anglvel_{a}_en")), "1");
    }
    assert_eq!(tree.read("scan_elements/in_timestamp_en"), "1");
    assert_eq!(tree.read("scan_elements/in_temp_en"), "0");
    assert_eq!(tree.read("current_timestamp_clock"), "monotonic");
    assert_eq!(tree.read("buffer/length"), "100");
    assert_eq!(tree.read("buffer/enable"), "1");
    assert!(reader.stamps_monotonic());
    // Without temp: accel 0,2,4; gyro 6,8,10; padding to 16; stamp 16.
    assert_eq!(reader.record_bytes(), 24);
}

fn open_err(tree: &Tree, configure: bool) -> String {
    IioReader::open(&tree.config(configure))
        .unwrap_err()
        .to_string()
}

/// Opening `tree` as it is (not configuring it) fails with a message that starts with `prefix`.
#[track_caller]
fn assert_open_fails_with(tree: &Tree, prefix: &str) {
    let e = open_err(tree, false);
    assert!(e.starts_with(prefix), "{e}");
}

#[test]
fn errors_name_the_file_its_content_and_what_was_expected() {
    let tree = Tree::icm42688_like("errors", true);
    let dev = tree.dev.display().to_string();

    tree.remove("scan_elements/in_anglvel_z_en");
    let e = open_err(&tree, false);
    assert!(
        e.contains(&format!("{dev}/scan_elements/in_anglvel_z_en: missing")),
        "{e}"
    );
    let e = open_err(&tree, true);
    assert!(
        e.contains(&format!("{dev}/scan_elements/in_anglvel_z_en: missing")),
        "{e}"
    );
    tree.channel("in_anglvel_z", 6, "le:s16/16>>0", true);

    tree.file("scan_elements/in_accel_y_type", "le:s16/8>>0\n");
    assert_open_fails_with(
        &tree,
        &format!("{dev}/scan_elements/in_accel_y_type: holds \"le:s16/8>>0\"; expected [be|le]"),
    );
    tree.file("scan_elements/in_accel_y_type", "le:s16/16>>0\n");

    tree.remove("in_anglvel_scale");
    let e = open_err(&tree, false);
    assert_eq!(
        e,
        format!(
            "{dev}/in_anglvel_x_scale: missing, and so is {dev}/in_anglvel_scale; expected one \
             of them to hold the scale"
        )
    );
    tree.file("in_anglvel_scale", "fast\n");
    assert_open_fails_with(&tree, &format!("{dev}/in_anglvel_scale: holds \"fast\""));
    tree.file("in_anglvel_scale", "0.000532632\n");

    tree.file("scan_elements/in_accel_x_en", "0\n");
    assert_open_fails_with(
        &tree,
        &format!("{dev}/scan_elements/in_accel_x_en: holds \"0\"; expected \"1\""),
    );
    tree.file("scan_elements/in_accel_x_en", "1\n");

    tree.file("scan_elements/in_temp_index", "4\n");
    let e = open_err(&tree, false);
    assert!(e.contains("index 4 is also the index of"), "{e}");
    tree.file("scan_elements/in_temp_index", "3\n");

    tree.file("scan_elements/in_timestamp_index", "seven\n");
    assert_open_fails_with(&tree, &format!("{dev}/scan_elements/in_timestamp_index: holds \"seven\"; expected a non-negative integer"));
    tree.file("scan_elements/in_timestamp_index", "7\n");

    std::fs::remove_file(&tree.fifo).unwrap();
    assert_open_fails_with(&tree, &format!("{}: missing", tree.fifo.display()));

    let none = tree.config(false);
    let none = IioConfig {
        device_dir: tree.root.join("nothing"),
        ..none
    };
    let e = IioReader::open(&none).unwrap_err().to_string();
    assert!(e.contains("nothing/scan_elements: missing"), "{e}");
}
