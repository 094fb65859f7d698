//! ParaView output (SPEC §12): `.vtu` frames parse as valid VTK XML and round-trip every
//! field through an independent reader (vtkio), and the `.pvd` collection lists every frame
//! with its time.

mod common;

use tabletdem::engine::Device;
use tabletdem::io::vtu::{write_frames, ParticleFrame};
use tabletdem::protocol::compaction::compact;
use tabletdem::protocol::packing::generate_packing;
use vtkio::model::{Attribute, CellType, DataSet, IOBuffer, Piece, VertexNumbers};

/// The data array `name` of a piece's point data.
fn array<'a>(attrs: &'a [Attribute], name: &str) -> &'a IOBuffer {
    attrs
        .iter()
        .find_map(|a| match a {
            Attribute::DataArray(d) if d.name == name => Some(&d.data),
            _ => None,
        })
        .unwrap_or_else(|| panic!("no array {name}"))
}

#[test]
fn compaction_frames_round_trip_through_a_vtk_reader() {
    let s = common::setup(&common::fast_tablet_toml(
        r#"{ material = "PH101", count = 120 }, { material = "CCS", count = 20 }"#,
        0.25e-3,
        "",
        "",
    ));
    let (packing, _) = generate_packing(&s, &Device::Cpu, false).unwrap();
    let out = compact(&s, packing, &Device::Cpu, false).unwrap();
    // The loose packing, the peak, after unloading, after ejection.
    assert_eq!(out.frames.len(), 4);
    let peak = &out.frames[1];
    assert!(
        peak.contacts.iter().sum::<u32>() > peak.len() as u32,
        "a dense state"
    );
    assert!(peak
        .normal_force_n
        .iter()
        .all(|f| f.is_finite() && *f >= 0.0));
    let dir = tempfile::tempdir().unwrap();
    write_frames(dir.path(), "compaction", &out.frames).unwrap();

    for (k, frame) in out.frames.iter().enumerate() {
        let path = dir.path().join(format!("compaction_{k:03}.vtu"));
        let vtk = vtkio::Vtk::import(&path).unwrap_or_else(|e| panic!("{path:?}: {e:?}"));
        let DataSet::UnstructuredGrid { pieces, .. } = vtk.data else {
            panic!("not an unstructured grid");
        };
        let Piece::Inline(piece) = &pieces[0] else {
            panic!("not an inline piece");
        };
        let n = frame.len();
        let points: Vec<f64> = frame.pos.iter().flat_map(|p| p.to_array()).collect();
        assert_eq!(piece.points, IOBuffer::F64(points));
        let VertexNumbers::XML {
            connectivity,
            offsets,
        } = &piece.cells.cell_verts
        else {
            panic!("not XML cells");
        };
        assert_eq!(connectivity, &(0..n as u64).collect::<Vec<_>>());
        assert_eq!(offsets, &(1..=n as u64).collect::<Vec<_>>());
        assert!(piece.cells.types.iter().all(|t| *t == CellType::Vertex));
        let point = &piece.data.point;
        assert_eq!(
            array(point, "radius_m"),
            &IOBuffer::F64(frame.radius_m.clone())
        );
        assert_eq!(
            array(point, "radius_dry_m"),
            &IOBuffer::F64(frame.radius_dry_m.clone())
        );
        assert_eq!(
            array(point, "material"),
            &IOBuffer::U32(frame.material.clone())
        );
        assert_eq!(
            array(point, "wetted"),
            &IOBuffer::U8(frame.wetted.iter().map(|&w| w as u8).collect())
        );
        assert_eq!(
            array(point, "uptake_q"),
            &IOBuffer::F64(frame.uptake_q.clone())
        );
        assert_eq!(
            array(point, "contacts"),
            &IOBuffer::U32(frame.contacts.clone())
        );
        assert_eq!(
            array(point, "normal_force_n"),
            &IOBuffer::F64(frame.normal_force_n.clone())
        );
    }
    let pvd = std::fs::read_to_string(dir.path().join("compaction.pvd")).unwrap();
    for (k, frame) in out.frames.iter().enumerate() {
        let entry = format!(
            "<DataSet timestep=\"{:e}\" group=\"\" part=\"0\" file=\"compaction_{k:03}.vtu\"/>",
            frame.time_s
        );
        assert!(pvd.contains(&entry), "{entry} missing from\n{pvd}");
    }
}

#[test]
fn an_empty_frame_is_still_valid_vtk() {
    let dir = tempfile::tempdir().unwrap();
    write_frames(dir.path(), "empty", &[ParticleFrame::default()]).unwrap();
    let vtk = vtkio::Vtk::import(dir.path().join("empty_000.vtu")).unwrap();
    assert!(matches!(vtk.data, DataSet::UnstructuredGrid { .. }));
}
