use podokin::formats::c3d;

const DATA: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../shared/data");

fn read(rel: &str) -> Vec<u8> {
    std::fs::read(format!("{DATA}/{rel}")).unwrap()
}

#[test]
#[ignore]
fn dump() {
    for f in ["c3d/Gait.c3d", "c3d/Eb015pi.c3d"] {
        let b = read(f);
        let p = c3d::walk_parameters(&b).unwrap();
        println!("== {f} {:?}", p.processor);
        for q in &p.list {
            let v = if q.kind == -1 {
                format!("{:?}", p.strings(&b, &q.group, &q.name).unwrap())
            } else {
                format!(
                    "{:?}",
                    p.numbers(&b, &q.group, &q.name)
                        .unwrap()
                        .iter()
                        .take(40)
                        .collect::<Vec<_>>()
                )
            };
            println!(
                "{}:{} {} {:?} {}",
                q.group,
                q.name,
                q.kind,
                q.dims,
                &v[..v.len().min(300)]
            );
        }
        let m = c3d::read_markers(&b, None);
        match m {
            Ok(m) => println!(
                "markers {} frames {} rate {} warn {:?}",
                m.trajectories.names.len(),
                m.trajectories.frame_count(),
                m.trajectories.rate_hz,
                m.warnings
            ),
            Err(e) => println!("ERR {e}"),
        }
        let fo = c3d::read_forces(&b);
        match fo {
            Ok(f) => {
                println!(
                    "forces rate {} n {} plates {}",
                    f.forces.rate_hz,
                    f.forces.times_s.len(),
                    f.forces.plates.len()
                );
                for pl in &f.forces.plates {
                    let (k, mx) = pl
                        .force_n
                        .iter()
                        .enumerate()
                        .map(|(k, v)| (k, v[1]))
                        .fold((0, f64::MIN), |a, b| if b.1 > a.1 { b } else { a });
                    println!(
                        " max fy {mx} at {k}: {:?} cop {:?} free {}",
                        pl.force_n[k], pl.cop_m[k], pl.free_moment_nm[k]
                    );
                }
            }
            Err(e) => println!("ERR {e}"),
        }
    }
}

#[test]
#[ignore]
fn dump_analog() {
    for f in ["c3d/Gait.c3d", "c3d/Eb015pi.c3d"] {
        let b = read(f);
        let c = c3dio::C3d::from_bytes(&b).unwrap();
        let a = &c.analog;
        println!(
            "{f} rows {} cols {} spcpf {}",
            a.rows(),
            a.cols(),
            a.samples_per_channel_per_frame
        );
        for col in 0..12.min(a.cols()) {
            let v: Vec<f64> = (0..a.rows()).map(|r| a.analog[r][col]).collect();
            let mn = v.iter().cloned().fold(f64::MAX, f64::min);
            let mx = v.iter().cloned().fold(f64::MIN, f64::max);
            println!(
                " ch{} {} min {mn} max {mx} first {}",
                col + 1,
                a.labels.get(col).cloned().unwrap_or_default(),
                v[0]
            );
        }
        println!(
            " point rows {} cols {} p0 {:?}",
            c.points.rows(),
            c.points.cols(),
            c.points.points[0][0]
        );
    }
}
