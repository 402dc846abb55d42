"""VTK snapshots of a run for ParaView: discs, bonds and contacts, cracks. Pure, written by meshio.

The engine records the discs and every disc-disc interaction at each snapshot (EngineOutputs.
snapshots, SI); this module turns them into ``vtk/`` of the run directory:

* ``discs_<step>.vtu``: one point per disc (mm) with its id, class, radius, velocity,
  displacement since the start of loading, angular velocity and broken bonds;
* ``contacts_<step>.vtu``: a line between the centres of two discs for every interaction and every
  bond of the bonded specimen (broken ones included), with normal and shear force, contact type,
  bonded, broken and break mode;
* ``cracks_<step>.vtu``: one segment per bond broken by then, across the pair at its contact
  point (as wide as the bond, 2 min(R)), with the axial strain and step at which it broke;
* ``discs.pvd``, ``contacts.pvd``, ``cracks.pvd``: the time series, time = loading step (curve.csv's
  ``iter``); ``snapshots.csv``: step, time, axial strain and the moments each snapshot stands for.

Integer codes (VTK files carry numbers): contact_type 1 = I (coarse-coarse), 2 = II (fine-coarse),
3 = III (fine-fine); break_mode 0 = not broken, 1 = tensile, 2 = shear; class 0 fine, 1 coarse.

A crack dataset before the first break holds one placeholder: a zero-length segment at the centre
of the specimen with break_mode 0, break_step -1, contact_type 0 and a NaN strain. ParaView opens
a dataset without cells, but meshio (5.3) cannot read one, and a user's script reading the series
should not fail on its first files; ``read_snapshot`` leaves the placeholder out.
"""
from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import meshio
import numpy as np
import pandas as pd

from .engines.base import EngineOutputs
from .errors import ParseError
from .analysis.contacts import CONTACT_TYPES, contact_type
from .outputs import BREAK_MODES

MM = 1e-3
DATASETS = ("discs", "contacts", "cracks")
CONTACT_TYPE_CODE = {t: i + 1 for i, t in enumerate(CONTACT_TYPES)}
BREAK_MODE_CODE = {m: i + 1 for i, m in enumerate(BREAK_MODES)}


def snapshot_index(index: pd.DataFrame) -> pd.DataFrame:
    """One row per snapshot: step, time_s, axial_strain and the moments it stands for
    ('bonded', 's0.5MPa', 'peak', 'end', 'step' for one in between), joined by '+'."""
    by_step = index.groupby("iter", sort=True)
    return pd.DataFrame({
        "step": by_step["iter"].first().astype(int),
        "time_s": by_step["time_s"].first(),
        "axial_strain": by_step["axial_strain"].first(),
        "moments": by_step["label"].agg(lambda labels: "+".join(sorted(set(labels)))),
    }).reset_index(drop=True)


def _pair_keys(id1: np.ndarray, id2: np.ndarray) -> list[tuple[int, int]]:
    return list(zip(np.minimum(id1, id2).tolist(), np.maximum(id1, id2).tolist()))


def initial_bonds(raw: EngineOutputs) -> list[tuple[int, int]]:
    """The bonds of the bonded specimen: the bonded pairs of the 'bonded' snapshot and every bond
    that broke (one can part before that snapshot, while a triaxial specimen is consolidated;
    the engine detects it at its first scan)."""
    index = raw.snapshots["index"]
    bonded_step = index.loc[index["label"] == "bonded", "iter"]
    if len(bonded_step) != 1:
        raise ParseError("the snapshot tables have no single 'bonded' snapshot")
    c = raw.snapshots["contacts"]
    c = c[(c["iter"] == int(bonded_step.iloc[0])) & (c["bonded"] == 1)]
    bonds = sorted(set(_pair_keys(c["id1"].to_numpy(), c["id2"].to_numpy()))
                   | set(_pair_keys(raw.breaks["id1"].to_numpy(), raw.breaks["id2"].to_numpy())))
    if len(bonds) != int(raw.summary["n_bonds_initial"]):
        raise ParseError(f"the 'bonded' snapshot and the breaks hold {len(bonds)} bonds but the "
                         f"engine installed {raw.summary['n_bonds_initial']}")
    return bonds


def snapshot_meshes(particles: pd.DataFrame, discs: pd.DataFrame, contacts: pd.DataFrame,
                    bonds: list[tuple[int, int]], cracks: pd.DataFrame) -> dict[str, meshio.Mesh]:
    """The three datasets of one snapshot.

    particles: id, class, x_m, y_m, r_m at the start of loading; discs and contacts: the
    snapshot's rows (SI); bonds: the bonded specimen's pairs; cracks: rfca's cracks table
    (outputs.cracks_table) cut to the breaks detected by this snapshot.
    """
    particles = particles.sort_values("id").reset_index(drop=True)
    ids = particles["id"].to_numpy()
    now = discs.set_index("id").reindex(ids)
    if now["x_m"].isna().any():
        raise ParseError(f"a snapshot lacks {int(now['x_m'].isna().sum())} of the "
                         f"{len(ids)} discs")
    xy = now[["x_m", "y_m"]].to_numpy() / MM
    points = _f32(np.column_stack([xy, np.zeros(len(ids))]))
    position = {i: k for k, i in enumerate(ids.tolist())}
    cls = particles.set_index("id")["class"]
    radius = particles["r_m"].to_numpy() / MM

    broken_mode = dict(zip(_pair_keys(cracks["id1"].to_numpy(), cracks["id2"].to_numpy()),
                           cracks["mode"].map(BREAK_MODE_CODE).to_numpy()))
    current = _pair_keys(contacts["id1"].to_numpy(), contacts["id2"].to_numpy())
    seen = set(current)
    # bonds no longer interacting (broken in tension, or broken after the latest bond scan)
    gone = [b for b in bonds if b not in seen]
    pairs = np.array(current + gone, dtype=np.int64).reshape(-1, 2)
    mode = np.array([broken_mode.get(p, 0) for p in current + gone], dtype=np.int32)
    n_gone = len(gone)
    # a bond that stopped interacting is still bonded until the engine's next scan detects it
    bonded = np.concatenate([contacts["bonded"].to_numpy(dtype=np.int32),
                             (mode[len(current):] == 0).astype(np.int32)])
    contact_code = _type_codes(cls, pairs[:, 0], pairs[:, 1])
    # 32-bit indices: VTK's Int32 connectivity, smaller files
    lines = (np.vectorize(position.__getitem__, otypes=[np.int32])(pairs) if len(pairs)
             else pairs.astype(np.int32))
    contact_mesh = meshio.Mesh(points, [("line", lines)], cell_data={
        "normal_force_N": [_f32(np.concatenate([contacts["fn_N"].to_numpy(), np.zeros(n_gone)]))],
        "shear_force_N": [_f32(np.concatenate([contacts["fs_N"].to_numpy(), np.zeros(n_gone)]))],
        "contact_type": [contact_code],
        "bonded": [bonded],
        "broken": [(mode > 0).astype(np.int32)],
        "break_mode": [mode],
    })

    per_disc = np.zeros(len(ids), dtype=np.int32)
    if len(cracks):
        np.add.at(per_disc, [position[i] for i in cracks["id1"]], 1)
        np.add.at(per_disc, [position[i] for i in cracks["id2"]], 1)
    start = particles[["x_m", "y_m"]].to_numpy() / MM
    velocity = now[["vx_m_s", "vy_m_s"]].to_numpy() / MM
    vertices = np.arange(len(ids), dtype=np.int32).reshape(-1, 1)
    disc_mesh = meshio.Mesh(points, [("vertex", vertices)], point_data={
        "id": ids.astype(np.int32),
        "class": particles["class"].to_numpy(dtype=np.int32),
        "radius_mm": _f32(radius),
        "velocity_mm_s": _f32(np.column_stack([velocity, np.zeros(len(ids))])),
        "displacement_mm": _f32(np.column_stack([xy - start, np.zeros(len(ids))])),
        "angular_velocity_rad_s": _f32(now["wz_rad_s"].to_numpy()),
        "bonds_broken": per_disc,
    })
    return {"discs": disc_mesh, "contacts": contact_mesh,
            "cracks": _crack_mesh(cracks, xy, radius, position, cls)}


def _f32(values: np.ndarray) -> np.ndarray:
    """Single precision: 7 digits are plenty to look at, and the files are 40% smaller."""
    return np.asarray(values, dtype=np.float32)


def _type_codes(cls: pd.Series, id1: np.ndarray, id2: np.ndarray) -> np.ndarray:
    if not len(id1):
        return np.zeros(0, dtype=np.int32)
    names = contact_type(cls.loc[id1].to_numpy(), cls.loc[id2].to_numpy())
    return np.array([CONTACT_TYPE_CODE[t] for t in names], dtype=np.int32)


def _crack_mesh(cracks: pd.DataFrame, xy: np.ndarray, radius: np.ndarray,
                position: dict[int, int], cls: pd.Series) -> meshio.Mesh:
    """A segment per broken bond, centred at the pair's contact point now and perpendicular to
    the line of centres, 2 min(R1, R2) long: the crack follows the discs it separated."""
    if not len(cracks):
        centre = np.append((xy.min(axis=0) + xy.max(axis=0)) / 2, 0.0)
        return meshio.Mesh(_f32([centre, centre]), [("line", np.array([[0, 1]], dtype=np.int32))],
                           cell_data={"break_axial_strain": [_f32([np.nan])],
                                      "break_step": [np.array([-1], dtype=np.int64)],
                                      "break_mode": [np.zeros(1, dtype=np.int32)],
                                      "contact_type": [np.zeros(1, dtype=np.int32)]})
    a = np.array([position[i] for i in cracks["id1"]], dtype=np.int64)
    b = np.array([position[i] for i in cracks["id2"]], dtype=np.int64)
    n = len(cracks)
    points = np.zeros((2 * n, 3))
    if n:
        branch = xy[b] - xy[a]
        unit = branch / np.linalg.norm(branch, axis=1, keepdims=True)
        across = np.column_stack([-unit[:, 1], unit[:, 0]])
        r1, r2 = radius[a], radius[b]
        centre = xy[a] + branch * (r1 / (r1 + r2))[:, None]
        half = np.minimum(r1, r2)[:, None]
        points[0::2, :2] = centre - half * across
        points[1::2, :2] = centre + half * across
    return meshio.Mesh(_f32(points), [("line", np.arange(2 * n, dtype=np.int32).reshape(-1, 2))],
                       cell_data={
                           "break_axial_strain": [_f32(cracks["axial_strain"].to_numpy())],
                           "break_step": [cracks["iter"].to_numpy(np.int64)],
                           "break_mode": [cracks["mode"].map(BREAK_MODE_CODE).to_numpy(np.int32)],
                           "contact_type": [_type_codes(cls, cracks["id1"].to_numpy(),
                                                        cracks["id2"].to_numpy())],
                       })


def write_snapshots(out: Path, raw: EngineOutputs, cracks: pd.DataFrame) -> pd.DataFrame:
    """Write every snapshot of a run into ``out`` (vtk/) with a .pvd per dataset and
    snapshots.csv; returns that index (step, time, strain, moments, counts)."""
    out.mkdir(parents=True, exist_ok=True)
    index = snapshot_index(raw.snapshots["index"])
    bonds = initial_bonds(raw)
    discs = dict(tuple(raw.snapshots["discs"].groupby("iter")))
    contacts = dict(tuple(raw.snapshots["contacts"].groupby("iter")))
    empty = raw.snapshots["contacts"].iloc[:0]
    rows = []
    for step in index["step"]:
        if step not in discs:
            raise ParseError(f"snapshot {step} has no discs in the snapshot tables")
        meshes = snapshot_meshes(raw.particles, discs[step], contacts.get(step, empty), bonds,
                                 cracks[cracks["iter"] <= step])
        for name, mesh in meshes.items():
            meshio.write(out / _file_name(name, step), mesh, compression="zlib")
        c = meshes["contacts"].cell_data
        rows.append({"n_discs": len(meshes["discs"].points),
                     "n_contacts": int(len(c["bonded"][0])),
                     "n_bonds_intact": int(c["bonded"][0].sum()),
                     "n_bonds_broken": int((meshes["cracks"].cell_data["break_mode"][0] > 0).sum())})
    index = pd.concat([index, pd.DataFrame(rows, index=index.index)], axis=1)
    for name in DATASETS:
        _write_pvd(out / f"{name}.pvd", [(int(s), _file_name(name, s)) for s in index["step"]])
    index.to_csv(out / "snapshots.csv", index=False)
    return index


def _file_name(dataset: str, step: int) -> str:
    return f"{dataset}_{int(step):08d}.vtu"


def _write_pvd(path: Path, entries: list[tuple[int, str]]) -> None:
    """A ParaView collection: one DataSet per snapshot, time = loading step."""
    root = ET.Element("VTKFile", type="Collection", version="0.1", byte_order="LittleEndian")
    collection = ET.SubElement(root, "Collection")
    for step, file in entries:
        ET.SubElement(collection, "DataSet", timestep=str(step), group="", part="0", file=file)
    ET.indent(root)
    ET.ElementTree(root).write(path, xml_declaration=True, encoding="utf-8")


def read_pvd(path: Path) -> list[tuple[int, Path]]:
    """(step, file) of every snapshot in a .pvd collection, in time order."""
    root = ET.parse(path).getroot()
    return [(int(d.get("timestep")), Path(path).parent / d.get("file"))
            for d in root.iter("DataSet")]


def read_snapshot(path: Path) -> meshio.Mesh:
    """A snapshot read back with meshio; a crack dataset's placeholder (no break yet) is left
    out, so that it is an empty mesh with the dataset's cell arrays."""
    mesh = meshio.read(path)
    data = mesh.cell_data
    if "break_step" in data and (data["break_step"][0] < 0).all():
        return meshio.Mesh(np.zeros((0, 3)), [("line", np.zeros((0, 2), dtype=np.int64))],
                           cell_data={n: [v[0][:0]] for n, v in data.items()})
    return mesh
