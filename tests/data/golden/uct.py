# rfca deck for YADE: 'uct test'
# Rendered by rfca '0.2.0'. Rerun it by hand in this directory with
#     unshare -rn yade -n -x 'uct.py'
# (unshare -rn gives YADE a private network namespace, so its built-in Python and XMLRPC
# servers cannot be reached). Every value below is SI: m, Pa, N, kg, s, rad.
# Exit codes: 0 done, 1 Python error, 3 the simulation produced NaN, 4 a disc escaped.
import csv
import json
import math
import os
import sys

P = {
    'binder_dilution_factor': 1.0,
    'bond_area_pfc2d': True,
    'bond_cohesion_Pa': 1500000.0,
    'bond_gap_factor': 1.15,
    'bond_kn_over_ks': 1.2,
    'bond_model': 'parallel',
    'bond_modulus_Pa': 296000000.0,
    'bond_moment_factor': 1.0,
    'bond_radius_multiplier': 1.0,
    'bond_strength_seed': 1,
    'bond_strength_weibull_modulus': 0.0,
    'bond_tensile_Pa': 300000.0,
    'check_interval': 20,
    'checkpoint_records': 800,
    'compaction_dt_factor': 10.0,
    'compaction_max_steps': 100000,
    'compaction_step_fraction': 0.01,
    'compaction_stiffness_factor': 0.1,
    'consolidation_max_steps': 60000,
    'contact_kn_over_ks': 1.2,
    'contact_modulus_Pa': 75000000.0,
    'contact_release': False,
    'density_kg_m3': 2500.0,
    'density_scaling': 1.0,
    'fast_rate_factor': 1.0,
    'fast_rate_until_broken': 0.001,
    'fine_bond_strength_factor': 1.0,
    'fine_stiffness_factor': 1.0,
    'friction_rad': 0.5235987755982988,
    'gauge_fraction': 0.5,
    'genesis_porosity': 0.0,
    'grip_height_m': 0.0027,
    'ks_over_kn': 0.8333333333333334,
    'local_damping': 0.7,
    'max_axial_strain': 0.05,
    'min_peak_deviator_over_sigma3': 0.5,
    'min_strain_for_stop': 0.0005,
    'packing_csv': 'specimen/packing.csv',
    'pbond_update_interval': 100,
    'platen_friction_rad': 0.0,
    'porosity_change': 0.0,
    'post_peak_drop': 0.3,
    'post_peak_strain_window': 0.25,
    'progress_records': 40,
    'record_interval': 25,
    'relax_steps': 4000,
    'rolling_resistance': False,
    'rolling_stiffness': 0.25,
    'rolling_strength': 0.1,
    'scan_every_records': 8,
    'seating_checkpoint_steps': 2000,
    'seating_max_steps': 40000,
    'servo_gain': 0.5,
    'servo_interval': 2,
    'servo_max_step_fraction': 0.002,
    'sigma3_abs_tolerance_Pa': 2000.0,
    'sigma3_Pa': 0.0,
    'sigma3_tolerance': 0.01,
    'snapshot_stresses_Pa': [500000.0],
    'strain_rate_per_s': 0.4,
    'thickness_m': 0.001,
    'timestep_safety': 0.5,
    'unbalanced_tol': 0.01,
    'vtk_every': 5000,
    'wall_half_thickness_m': 0.0027,
    'young_coarse_Pa': 66666666.66666666,
    'young_fine_Pa': 196078431.372549,
}

THICKNESS = P['thickness_m']      # out-of-plane thickness t: stress = force / (length * t)
WALL_HALF = P['wall_half_thickness_m']
FINE, COARSE = 0, 1


def write_csv(name, header, rows):
    with open(name, 'w', newline='') as f:
        writer = csv.writer(f)
        writer.writerow(header)
        writer.writerows(rows)


def read_csv(name):
    with open(name, newline='') as f:
        return list(csv.DictReader(f))


def make_materials(friction_rad, cohesive):
    """Fine and coarse grain materials (per-class stiffness) and a non-cohesive wall material."""
    common = dict(poisson=P['ks_over_kn'], frictionAngle=friction_rad, density=P['density_kg_m3'],
                  isCohesive=cohesive, momentRotationLaw=bool(P['rolling_resistance']),
                  alphaKr=P['rolling_stiffness'], etaRoll=P['rolling_strength'])
    fine = O.materials.append(CohFrictMat(young=P['young_fine_Pa'], label='fine', **common))
    coarse = O.materials.append(CohFrictMat(young=P['young_coarse_Pa'], label='coarse', **common))
    wall = O.materials.append(CohFrictMat(young=P['young_coarse_Pa'], poisson=P['ks_over_kn'],
                                          frictionAngle=P['platen_friction_rad'],
                                          density=P['density_kg_m3'], isCohesive=False,
                                          label='wall'))
    return {FINE: fine, COARSE: coarse}, wall


def add_wall(center, half_extents, material):
    """A fixed box: position is driven only through state.vel."""
    return O.bodies.append(utils.box(center=center, extents=half_extents, fixed=True,
                                     material=material, wire=True))


def add_disc(x, y, r, material):
    b = utils.sphere((x, y, 0.0), r, material=material)
    b.state.blockedDOFs = 'zXY'   # 2D: move in the x-y plane, rotate about z only
    return O.bodies.append(b)


def install_engines():
    O.engines = [
        ForceResetter(),
        InsertionSortCollider([Bo1_Sphere_Aabb(label='bo1'), Bo1_Box_Aabb()]),
        InteractionLoop(
            [Ig2_Sphere_Sphere_ScGeom6D(label='ig2'), Ig2_Box_Sphere_ScGeom6D()],
            [Ip2_CohFrictMat_CohFrictMat_CohFrictPhys(label='ip2')],
            [Law2_ScGeom6D_CohFrictPhys_CohesionMoment(label='law')]),
        GlobalStiffnessTimeStepper(timestepSafetyCoefficient=P['timestep_safety'],
                                   timeStepUpdateInterval=50, label='stepper'),
        NewtonIntegrator(damping=P['local_damping'], label='newton'),
    ]


def advance(steps):
    """Run synchronously: O.step() has no polling delay, unlike many short O.run(n, True)."""
    for _ in range(int(steps)):
        O.step()


def wall_force(body_id, axis):
    return O.forces.f(body_id)[axis]


def wall_stiffness(body_id):
    """Sum of normal stiffnesses of the wall's contacts (for the servo gain)."""
    return sum(i.phys.kn for i in O.interactions.withBody(body_id) if i.isReal)


def servo_velocity(force_error, stiffness, interval, max_step):
    """Wall speed that removes gain * force_error / stiffness of displacement per servo interval,
    capped at max_step metres per step (> 0: move towards the specimen)."""
    v_max = max_step / O.dt
    if stiffness > 0:
        v = P['servo_gain'] * force_error / stiffness / (O.dt * interval)
    else:
        v = v_max if force_error > 0 else 0.0
    return max(-v_max, min(v_max, v))


def progress(record):
    """A progress record for rfca, which reads the log while the engine runs."""
    print('RFCA_PROGRESS ' + json.dumps(record))
    sys.stdout.flush()


def check_finite(*values):
    if not all(math.isfinite(v) for v in values):
        print('RFCA_NAN at iteration %d' % O.iter)
        sys.stdout.flush()
        sys.exit(3)


# A checkpoint is the whole simulation with the deck's own state (JSON in its O.tags) in one file;
# a rerun in the same directory resumes from it. A deck goes on from the reloaded checkpoint after
# every save, as a resumed one does, so both give the same bytes: O.save keeps neither the
# collider's sorted bounds (nor the potential contacts they found) nor the last step's forces, so
# a run that went on from its memory would order its contacts, and sum their forces, otherwise.
CHECKPOINT, STATE_TAG = 'checkpoint.yade.gz', 'rfca_checkpoint'


def save_checkpoint(state):
    """Save the simulation with ``state`` inside it, atomically: a kill mid-save leaves the last
    checkpoint whole, and the state never belongs to another save."""
    O.tags[STATE_TAG] = json.dumps(state)
    O.save('tmp-' + CHECKPOINT)
    os.replace('tmp-' + CHECKPOINT, CHECKPOINT)


def load_checkpoint():
    """Load the checkpoint's simulation (bodies, contacts, labelled engines); returns its state."""
    O.load(CHECKPOINT)
    return json.loads(O.tags[STATE_TAG])


def disc_ids():
    return [b.id for b in O.bodies if isinstance(b.shape, Sphere)]




# PFC's linear parallel bond (Potyondy and Cundall 2004; PFC 6 "linearpbond"), bond_model =
# 'parallel', on YADE's cohesive contact. A bond of radius Rb = lambda min(R1, R2), area
# A = 2 Rb t and inertia I = 2 Rb^3 t / 3 acts in parallel with the linear contact:
#     bond:    F_b = kn_b (u - u0), dF_bs = -ks_b du_s, M = -(kn_b / A) I theta   (elastic)
#     contact: F_c = kn_c (u - ur) while u > ur, nothing in tension
# and breaks when sigma = -F_b / A + beta |M| Rb / I reaches its tensile strength, or when
# |F_bs| / A reaches c + (F_b / A) tan(phi). The contact's reference overlap ur is 0 (PFC's
# reference gap of zero: the contact keeps the force the genesis locked in), or with
# contact_release the overlap at bonding (PFC's reference gap set to it: no force is locked in).
# YADE's CohFrictPhys has one spring per direction and checks -F > normalAdhesion and
# |F_s| > shearAdhesion + F tan every step: the deck sets those so that they are PFC's criteria,
# with the moment and the contact's overlap read every pbond_update_interval steps (the only lag:
# docs/parallel-bond.md measures its error). A tensile break erases the interaction (a new
# contact forms if the discs still overlap); after a shear break the update strips the bond's
# stiffness, shear share and moment, leaving the contact. A released bond must not be erased:
# its discs still overlap by about ur, and YADE's new contact would push them apart with
# kn_c ur at once. So YADE yields it instead of breaking it (fragile off), and the update that
# finds it yielded breaks it and leaves its contact, which keeps ur and is erased only once the
# discs part (PFC's no-tension linear contact, incremental: unpMax 0).
KN_C, KS_C, KN_B, KS_B, UN0, AREA, INERTIA, RADIUS, TENSILE, COHESION, TOUCHING, UR = range(12)
pbonds = {}        # (id1, id2) -> the bond's record (indices above), intact parallel bonds only
pbond_breaks = {}  # (id1, id2) -> 'tensile' or 'shear': released bonds the update broke


def install_parallel_bond(i, r1, r2, stiffness_factor, tensile, cohesion):
    """Install a parallel bond on interaction i between discs of radii r1 and r2, stress-free at
    the current overlap, and return its record: its geometry and the stiffness of bond and
    contact from P (the per-unit-area form 2 min(R) t / (R1 + R2), times stiffness_factor). Its
    bending acts from the rotations at bonding (YADE's initRotations)."""
    radius = P['bond_radius_multiplier'] * min(r1, r2)
    area = 2.0 * radius * THICKNESS
    shape = stiffness_factor * 2.0 * min(r1, r2) * THICKNESS / (r1 + r2)
    kn_contact = P['contact_modulus_Pa'] * shape
    kn_bond = P['bond_modulus_Pa'] * shape * P['bond_radius_multiplier']
    u0 = i.geom.penetrationDepth
    rec = [kn_contact, kn_contact / P['contact_kn_over_ks'], kn_bond, kn_bond / P['bond_kn_over_ks'],
           u0, area, 2.0 * radius ** 3 * THICKNESS / 3.0, radius, tensile, cohesion, None,
           max(u0, 0.0) if P['contact_release'] else 0.0]
    i.phys.momentRotationLaw, i.phys.cohesionBroken = True, False
    i.phys.fragile = rec[UR] == 0   # a released bond yields; the update breaks it
    i.phys.kr, i.phys.ktw = kn_bond / area * rec[INERTIA], 0.0
    i.phys.maxRollPl = -1.0   # the bond bends elastically until it breaks
    i.phys.moment_bending = Vector3(0, 0, 0)
    refresh_parallel_bond(i, i.phys, rec)
    return rec


def bond_unp(rec):
    """The plastic offset of YADE's one spring: F = kn_b (u - u0) + kn_c (u - ur) with the
    contact, kn_b (u - u0) without it."""
    contact = rec[KN_C] * rec[UR] if rec[TOUCHING] else 0.0
    return (rec[KN_B] * rec[UN0] + contact) / (rec[KN_B] + (rec[KN_C] if rec[TOUCHING] else 0.0))


def set_bond_regime(phys, rec, touching):
    """The springs for whether the contact acts (PFC's linear contact carries no tension); and
    the friction term of the shear check, scaled by the whole shear stiffness over the bond's."""
    if rec[TOUCHING] and not touching:
        phys.shearForce = phys.shearForce * (rec[KS_B] / phys.ks)   # the contact's share goes
    rec[TOUCHING] = touching
    phys.kn = rec[KN_B] + (rec[KN_C] if touching else 0.0)
    phys.ks = rec[KS_B] + (rec[KS_C] if touching else 0.0)
    phys.unp = bond_unp(rec)
    phys.tangensOfFrictionAngle = phys.ks / rec[KS_B] * math.tan(P['friction_rad'])


def refresh_parallel_bond(i, phys, rec):
    """Set the strengths YADE's law checks every step to PFC's criteria at the current moment and
    overlap: -F > A (sigma_c - beta |M| Rb / I) - F_c, and |F_s| > (ks / ks_b)(A c + F_b tan)."""
    un = i.geom.penetrationDepth
    touching = un > rec[UR]
    if touching is not rec[TOUCHING]:
        set_bond_regime(phys, rec, touching)
    contact = rec[KN_C] * (un - rec[UR]) if touching else 0.0
    area = rec[AREA]
    phys.normalAdhesion = (area * rec[TENSILE] - contact - P['bond_moment_factor'] * area
                           * rec[RADIUS] / rec[INERTIA] * phys.moment_bending.norm())
    phys.shearAdhesion = (area * rec[COHESION] * phys.ks / rec[KS_B]
                          - contact * phys.tangensOfFrictionAngle)


def yielded(i, phys, rec):
    """How a released bond failed since the last update, or None: YADE moved its spring's offset
    (tension beyond normalAdhesion) or holds its shear force at the cap."""
    if phys.unp != bond_unp(rec):
        return 'tensile'
    # the normal force as YADE's law took it this step (its normalForce reads 0 in tension)
    normal = phys.kn * (i.geom.penetrationDepth - phys.unp)
    cap = max(0.0, phys.shearAdhesion + normal * phys.tangensOfFrictionAngle)
    return 'shear' if phys.shearForce.norm() >= cap * (1.0 - 1e-9) else None


def strip_parallel_bond(i, rec):
    """A broken bond leaves the linear contact alone: its stiffness, its share of the shear force,
    no moment and no strength (YADE's law already zeroed the adhesions of a fragile bond). A
    released contact keeps its reference overlap and carries no tension (it yields, and is erased
    once the discs part)."""
    phys = i.phys
    phys.shearForce = phys.shearForce * (rec[KS_C] / phys.ks)
    phys.kn, phys.ks, phys.unp = rec[KN_C], rec[KS_C], rec[UR]
    phys.tangensOfFrictionAngle = math.tan(P['friction_rad'])
    phys.moment_bending = Vector3(0, 0, 0)
    if rec[UR] > 0:
        phys.normalAdhesion, phys.shearAdhesion, phys.cohesionBroken = 0.0, 0.0, True
        phys.unpMax = 0.0
    if P['rolling_resistance']:   # back to the rolling resistance of an unbonded contact
        phys.kr = P['rolling_stiffness'] * phys.ks * i.geom.refR1 * i.geom.refR2
        phys.maxRollPl = P['rolling_strength'] * min(i.geom.refR1, i.geom.refR2)
    else:
        phys.kr, phys.momentRotationLaw = 0.0, False


def update_parallel_bonds():
    """Every pbond_update_interval steps: break the released bonds that yielded, refresh each
    intact bond, strip the ones broken in shear and forget the ones gone (broken in tension)."""
    interactions = O.interactions
    for key, rec in list(pbonds.items()):
        try:
            i = interactions[key[0], key[1]]
        except IndexError:   # erased: broken in tension
            i = None
        if i is None or not i.isReal:
            del pbonds[key]
            continue
        phys = i.phys
        mode = yielded(i, phys, rec) if rec[UR] > 0 else None
        if mode is not None:
            pbond_breaks[key] = mode
        if mode is not None or phys.cohesionBroken:
            strip_parallel_bond(i, pbonds.pop(key))
        else:
            refresh_parallel_bond(i, phys, rec)


def parallel_bond_state():
    """The intact bonds' records and the released bonds' breaks as JSON can keep them (a
    checkpoint's part)."""
    return {'bonds': [[key[0], key[1]] + rec for key, rec in sorted(pbonds.items())],
            'breaks': [[key[0], key[1], mode] for key, mode in sorted(pbond_breaks.items())]}


def restore_parallel_bonds(state):
    pbonds.clear()
    pbonds.update({(row[0], row[1]): row[2:] for row in state['bonds']})
    pbond_breaks.clear()
    pbond_breaks.update({(row[0], row[1]): row[2] for row in state['breaks']})


# Load the compacted specimen, bond it, load it quasi-statically and record what the paper reports.
# Fewer steps per test, each choice checked by bench/quasi_static.py (docs/methods.md): with
# density_scaling > 1 every disc's inertia is scaled (YADE's density scaling) so that the loading
# timestep is density_scaling times the true-mass one; the platen runs fast_rate_factor times
# faster until the first bonds break, then at the test's strain rate; the test stops once the load
# has fallen post_peak_drop below its peak. Every checkpoint_records curve records the test
# checkpoints (save_checkpoint) and goes on from the reloaded file: a test killed and rerun in
# this directory resumes from its last checkpoint and gives the same bytes.
import random
import time
process_start = time.time()


def extent(rows, axis):
    return (max(float(r[axis]) + float(r['r_m']) for r in rows)
            - min(float(r[axis]) - float(r['r_m']) for r in rows))


def box_porosity(rows):
    """2D porosity of discs in the box of their extent (the platens' and walls' box)."""
    solid = sum(math.pi * float(r['r_m']) ** 2 for r in rows)
    return 1.0 - solid / (extent(rows, 'x_m') * extent(rows, 'y_m'))


def scaled(rows, beta):
    """The packing compressed (beta < 1) or expanded affinely about its centre, radii kept."""
    xc = sum(float(r['x_m']) for r in rows) / len(rows)
    yc = sum(float(r['y_m']) for r in rows) / len(rows)
    return [dict(r, x_m=xc + beta * (float(r['x_m']) - xc), y_m=yc + beta * (float(r['y_m']) - yc))
            for r in rows]


def near_pairs(factor):
    """Disc pairs closer than factor * (R1 + R2) that do not touch, found on a grid."""
    cell = 2.0 * factor * max(O.bodies[i].shape.radius for i in discs)
    grid = {}
    for i in discs:
        p = O.bodies[i].state.pos
        grid.setdefault((int(p[0] // cell), int(p[1] // cell)), []).append(i)
    pairs = []
    for (cx, cy), members in grid.items():
        for gx in (cx - 1, cx, cx + 1):
            for gy in (cy - 1, cy, cy + 1):
                for j in grid.get((gx, gy), ()):
                    for i in members:
                        if i < j and not (O.interactions.has(i, j) and O.interactions[i, j].isReal):
                            reach = factor * (O.bodies[i].shape.radius + O.bodies[j].shape.radius)
                            if (O.bodies[i].state.pos - O.bodies[j].state.pos).norm() < reach:
                                pairs.append((i, j))
    return pairs


def is_disc_pair(i):
    return i.id1 >= first_disc and i.id2 >= first_disc


def weibull_factors(pairs, modulus, seed):
    """Per-bond strength factors of mean 1 from a Weibull law of this modulus (1.0 each for 0),
    drawn by inverse transform in sorted pair order from a generator seeded with the specimen
    seed: a rerun draws the same strengths (no hash-ordered set or dict decides the order)."""
    if modulus == 0:
        return dict.fromkeys(pairs, 1.0)
    rng, scale = random.Random(seed), 1.0 / math.gamma(1.0 + 1.0 / modulus)
    return {key: scale * (-math.log(1.0 - rng.random())) ** (1.0 / modulus)
            for key in sorted(pairs)}


def effect_record():
    """What the engine applies at the boundaries and contacts now, read back from its own
    interactions: each wall's contact friction angles, and the disc contacts carrying a moment."""
    friction = {name: sorted({round(math.degrees(math.atan(i.phys.tangensOfFrictionAngle)), 9)
                              for i in O.interactions.withBody(wid) if i.isReal})
                for name, wid in walls.items()}
    moments = {'bonded': 0, 'unbonded': 0}
    for i in O.interactions:
        if i.isReal and is_disc_pair(i) and i.phys.moment_bending.norm() > 0:
            moments['bonded' if (min(i.id1, i.id2), max(i.id1, i.id2)) in intact else 'unbonded'] += 1
    return {'wall_friction_deg': friction, 'moment_contacts': moments}


def normal_force(i, key):
    """> 0 compression, < 0 a bond in tension: YADE's kn (u - unp) from the springs as they are
    now (right after bonding too, before any step has refreshed the interaction's force), no
    tension without a bond."""
    fn = i.phys.kn * (i.geom.penetrationDepth - i.phys.unp)
    return fn if key in intact else max(fn, 0.0)


def contact_rows():
    rows = []
    for i in O.interactions:
        if not (i.isReal and is_disc_pair(i)):
            continue
        key = (min(i.id1, i.id2), max(i.id1, i.id2))
        cp = i.geom.contactPoint
        fn = normal_force(i, key)
        rows.append((key[0], key[1], O.bodies[key[0]].shape.radius, O.bodies[key[1]].shape.radius,
                     cp[0], cp[1], fn, int(key in intact)))
    return rows


def scan_bonds(axial_strain):
    """A bonded pair that is gone broke in tension; one flagged cohesionBroken broke in shear."""
    state = {}
    for i in O.interactions:
        if i.isReal and is_disc_pair(i):
            state[(min(i.id1, i.id2), max(i.id1, i.id2))] = i.phys.cohesionBroken
    for key in sorted(k for k in intact if state.get(k, True)):
        # a released parallel bond's contact stays: the update that broke it says how
        mode = pbond_breaks.get(key) or ('tensile' if key not in state else 'shear')
        intact.discard(key)
        p1, p2 = O.bodies[key[0]].state.pos, O.bodies[key[1]].state.pos
        r1, r2 = O.bodies[key[0]].shape.radius, O.bodies[key[1]].shape.radius
        at = p1 + (p2 - p1) * (r1 / (r1 + r2))
        breaks.append((key[0], key[1], mode, O.iter, O.time, axial_strain, at[0], at[1]))


def inertial_density():
    """The discs' mean density as their motion feels it: true, or scaled up by density scaling."""
    volume = sum(4.0 / 3.0 * math.pi * O.bodies[i].shape.radius ** 3 for i in discs)
    if P['density_scaling'] == 1:
        return sum(O.bodies[i].state.mass for i in discs) / volume
    # a disc the stepper has not scaled yet (no stressed contact) moves with its true mass
    return sum(O.bodies[i].state.mass / (O.bodies[i].state.densityScaling
                                         if O.bodies[i].state.densityScaling > 0 else 1.0)
               for i in discs) / volume


def inertial_number(pressure):
    """I = strain rate * d * sqrt(rho / p): below 1e-3 the test is quasi-static."""
    return loading_rate * mean_diameter * math.sqrt(effective_density / max(pressure, 1e3))


def mean_x(ids):
    return sum(O.bodies[i].state.pos[0] for i in ids) / len(ids)


def specimen_width():
    """Free lateral boundaries: W0 plus the change in distance between the mean x of the discs in
    the two side bands (robust to a single loose disc, unlike the outer extent)."""
    return W0 + mean_x(right_side) - mean_x(left_side) - side_gap0


def platen_gap():
    return (O.bodies[walls['top']].state.pos[1] - O.bodies[walls['bottom']].state.pos[1]
            - 2.0 * WALL_HALF)



LOAD_SIGN = 1.0   # compression positive


def measure():
    """Axial and lateral strain (compression positive), axial and lateral stress in Pa."""
    s_axial = 0.5 * (wall_force(walls['top'], 1) - wall_force(walls['bottom'], 1)) / (W0 * THICKNESS)
    return (H0 - platen_gap()) / H0, (W0 - specimen_width()) / W0, s_axial, 0.0


def set_rate(rate):
    O.bodies[walls['top']].state.vel = Vector3(0, -rate * H0, 0)



def set_gauge(reference):
    """Internal strain gauge (PFC's measurement region): the discs whose centres lay in the
    central gauge_fraction of the width and height at the start of loading, at those positions.
    Its strain is their least-squares displacement gradient, free of the platens and grips."""
    global gauge_ref, gauge_dx, gauge_sxx, gauge_sxy, gauge_syy, gauge_det
    gauge_ref = reference
    x0 = sum(p[0] for p in reference.values()) / len(reference)
    y0 = sum(p[1] for p in reference.values()) / len(reference)
    gauge_dx = {i: (p[0] - x0, p[1] - y0) for i, p in reference.items()}
    gauge_sxx = sum(d[0] * d[0] for d in gauge_dx.values())
    gauge_sxy = sum(d[0] * d[1] for d in gauge_dx.values())
    gauge_syy = sum(d[1] * d[1] for d in gauge_dx.values())
    gauge_det = gauge_sxx * gauge_syy - gauge_sxy ** 2


def gauge_strain():
    """(axial, lateral) strain of the gauge region, compression positive: -du_y/dy and -du_x/dx
    of the displacement field fitted by least squares to its discs."""
    bx = by = cx = cy = 0.0   # sums of dx * u_x, dy * u_x, dx * u_y, dy * u_y
    for i, (dx, dy) in gauge_dx.items():
        p, p0 = O.bodies[i].state.pos, gauge_ref[i]
        ux, uy = p[0] - p0[0], p[1] - p0[1]
        bx += dx * ux
        by += dy * ux
        cx += dx * uy
        cy += dy * uy
    du_x_dx = (gauge_syy * bx - gauge_sxy * by) / gauge_det
    du_y_dy = (gauge_sxx * cy - gauge_sxy * cx) / gauge_det
    return -du_y_dy, -du_x_dx


# VTK snapshots: the discs and every disc-disc interaction at the contact-table moments and every
# vtk_every loading steps (at the first curve record after each multiple), kept in memory and
# written as compact SI tables at the end; rfca turns them into ParaView files (rfca/vtk.py).
def vtk_snapshot(label, axial_strain):
    """Record the state now under label; a later call with the same label (the peak) replaces it."""
    if label in vtk_taken:
        old = vtk_taken.pop(label)
        if old not in vtk_taken.values():
            del vtk_state[old]
    vtk_taken[label] = O.iter
    bodies = [O.bodies[i] for i in discs]
    vtk_state[O.iter] = (
        O.time, axial_strain,
        [(b.id, '%.9g' % b.state.pos[0], '%.9g' % b.state.pos[1], '%.6g' % b.state.vel[0],
          '%.6g' % b.state.vel[1], '%.6g' % b.state.angVel[2]) for b in bodies],
        [(i.id1, i.id2, '%.6g' % normal_force(i, key), '%.6g' % i.phys.shearForce.norm(),
          int(key in intact))
         for i, key in ((i, (min(i.id1, i.id2), max(i.id1, i.id2))) for i in O.interactions)
         if i.isReal and is_disc_pair(i)])


def vtk_snapshot_if_due(axial_strain):
    global vtk_next
    if O.iter >= vtk_next:
        vtk_snapshot('step%d' % O.iter, axial_strain)
        vtk_next += P['vtk_every'] * (1 + (O.iter - vtk_next) // P['vtk_every'])


def write_vtk_raw():
    """snapshots_raw.csv (one row per label) and the discs and interactions of every snapshot."""
    import gzip
    write_csv('snapshots_raw.csv', ['label', 'iter', 'time_s', 'axial_strain'],
              sorted(('step' if k.startswith('step') else k, it, vtk_state[it][0], vtk_state[it][1])
                     for k, it in vtk_taken.items()))
    for name, header, part in (
            ('snapshot_discs_raw.csv.gz', ['iter', 'id', 'x_m', 'y_m', 'vx_m_s', 'vy_m_s', 'wz_rad_s'], 2),
            ('snapshot_contacts_raw.csv.gz', ['iter', 'id1', 'id2', 'fn_N', 'fs_N', 'bonded'], 3)):
        with gzip.open(name, 'wt', newline='') as f:
            writer = csv.writer(f)
            writer.writerow(header)
            for it in sorted(vtk_state):
                writer.writerows((it,) + tuple(row) for row in vtk_state[it][part])


def set_density_scaling(dt, target_dt, previous_dt):
    """The loading timestep and, with density scaling, YADE's per-disc inertia scaling to it (O.save
    keeps the discs' scaling but not the engines' switches, so a resume sets them again)."""
    O.dt = dt
    stepper.previousDt = previous_dt
    if P['density_scaling'] != 1:
        stepper.targetDt = target_dt
        newton.densityScaling = True


# The deck's state: what a resume needs besides the simulation itself (sets as lists, dicts
# keyed by disc id as pairs: JSON keeps neither).
STATE = ['X_LO', 'X_HI', 'Y_LO', 'Y_HI', 'W0', 'H0', 'X_MID', 'Y_MID', 'walls', 'first_disc',
         'n_discs', 'R_MIN', 'intact', 'n_bonds_initial', 'porosity_at_bonding',
         'released_contacts', 'bond_rows', 'particle_rows',
         'mean_diameter', 'left_side', 'right_side', 'side_gap0', 'snapshots', 'snapshot_strain',
         'pending_levels', 'vtk_taken', 'vtk_state', 'vtk_next', 'ref', 'gauge_ref', 'curve',
         'breaks', 'peak_load', 'peak_strain', 'peak_rows', 'peak_rows_load', 'stop_reason', 'records',
         'bonds_at_loading', 'min_breaks_post_peak', 'loading_rate', 'rate_switch', 'target_dt',
         'loaded_s', 'loading_from_iter', ]
ID_KEYED = ('vtk_state', 'gauge_ref')
checkpoint_timing = {'checkpoints': 0, 'checkpoint_wall_s': 0.0}


def checkpoint():
    """Save the simulation with the deck's state, then go on from the reloaded file exactly as a
    rerun would."""
    global loaded_s
    started = time.time()
    loaded_s += started - loop_start
    state = {name: globals()[name] for name in STATE}
    state['intact'] = sorted(intact)
    state['pbonds'] = parallel_bond_state()
    state.update({name: sorted(globals()[name].items()) for name in ID_KEYED})
    state['dt'], state['previous_dt'] = O.dt, stepper.previousDt
    save_checkpoint(state)
    resume()
    checkpoint_timing['checkpoints'] += 1
    checkpoint_timing['checkpoint_wall_s'] += time.time() - started


def resume():
    """Continue from the checkpoint: the simulation and the deck's state, set as globals."""
    global discs, disc_class, effective_density, loop_start
    saved = load_checkpoint()
    globals().update({name: saved[name] for name in STATE})
    globals()['intact'] = {tuple(key) for key in saved['intact']}
    restore_parallel_bonds(saved['pbonds'])
    globals().update({name: {int(k): v for k, v in saved[name]} for name in ID_KEYED})
    discs = list(range(first_disc, first_disc + n_discs))
    disc_class = {i: (FINE if O.bodies[i].material.label == 'fine' else COARSE) for i in discs}
    set_density_scaling(saved['dt'], target_dt, saved['previous_dt'])
    set_gauge(gauge_ref)
    effective_density = inertial_density()
    loop_start = time.time()


# a confined specimen's deviator dips at the first bursts of breaks, long before it fails; a
# frictional packing fails no lower than sigma3 (Kp - 1), Kp = tan^2(45 deg + phi / 2), half of
# sigma3 at phi = 11.5 deg: a lower peak is no failure
min_peak_load = P['min_peak_deviator_over_sigma3'] * P['sigma3_Pa']
resumed_at_iter = None
if os.path.exists(CHECKPOINT):
    resume()
    resumed_at_iter = O.iter
    progress({'stage': 'loading_resumed', 'steps': O.iter, 'records': records})
else:
    
    packing = read_csv(P['packing_csv'])
    # The genesis porosity (genesis_porosity) and density_by_H: the mix sets in a mould that holds it
    # at genesis_porosity (or the compacted packing's porosity), moved by porosity_change: the
    # packing is compressed or expanded affinely to it before bonding, and the bonds take the new
    # overlaps (or gaps) stress-free (with contact_release the contacts too).
    target_porosity = P['genesis_porosity'] or None
    if P['porosity_change'] != 0:
        target_porosity = (target_porosity or box_porosity(packing)) + P['porosity_change']
    if target_porosity is not None:
        if not 0.01 <= target_porosity <= 0.6:
            raise ValueError('genesis_porosity and porosity_slope_per_H move the porosity to %g, '
                             'outside [0.01, 0.6]' % target_porosity)
        lo, hi = 0.5, 1.5   # the porosity rises with beta: bisect
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if box_porosity(scaled(packing, mid)) < target_porosity else (lo, mid)
        packing = scaled(packing, 0.5 * (lo + hi))
    porosity_at_bonding = box_porosity(packing)
    # Platens and walls start at the discs' extent, so loading starts from a stress-free specimen.
    X_LO = min(float(row['x_m']) - float(row['r_m']) for row in packing)
    X_HI = max(float(row['x_m']) + float(row['r_m']) for row in packing)
    Y_LO = min(float(row['y_m']) - float(row['r_m']) for row in packing)
    Y_HI = max(float(row['y_m']) + float(row['r_m']) for row in packing)
    W0, H0, X_MID, Y_MID = X_HI - X_LO, Y_HI - Y_LO, 0.5 * (X_LO + X_HI), 0.5 * (Y_LO + Y_HI)
    materials, wall_material = make_materials(P['friction_rad'], True)
    walls = {}

    walls['bottom'] = add_wall((X_MID, Y_LO - WALL_HALF, 0), (W0, WALL_HALF, WALL_HALF), wall_material)
    walls['top'] = add_wall((X_MID, Y_HI + WALL_HALF, 0), (W0, WALL_HALF, WALL_HALF), wall_material)

    # Discs take their ids in spatial order (bands four finest radii tall, each left to right), so
    # that touching discs lie near each other in memory: a 28,000-disc paper specimen stepped 1.5
    # times faster so than in the packing's order (docs/methods.md).
    band = 4.0 * min(float(row['r_m']) for row in packing)
    packing.sort(key=lambda row: (int((float(row['y_m']) - Y_LO) // band), float(row['x_m'])))
    first_disc = len(O.bodies)
    for row in packing:
        add_disc(float(row['x_m']), float(row['y_m']), float(row['r_m']), materials[int(row['class'])])
    discs = list(range(first_disc, len(O.bodies)))
    n_discs = len(discs)
    R_MIN = min(O.bodies[i].shape.radius for i in discs)
    disc_class = {i: (FINE if O.bodies[i].material.label == 'fine' else COARSE) for i in discs}


    # Bonding: every disc pair closer than bond_gap_factor * (R1 + R2) gets a cohesive bond, installed
    # stress-free (unp = current overlap). Stiffness and strength follow the PFC2D parallel-bond form
    # k = E * 2 min(R) t / (R1 + R2) (docs/mapping.md); YADE keeps one stiffness for bond and contact.
    install_engines()
    # Platens and lateral walls take platen_friction whatever the grains' friction: YADE's default,
    # the smaller of the two materials' angles, would cap it at the grain friction angle.
    ip2.frictAngle = MatchMaker(matches=[(wall_material, materials[c], P['platen_friction_rad'])
                                         for c in (FINE, COARSE)], algo='min')
    if P['rolling_resistance']:
        # The moment law at every disc contact, not only at intact bonds (YADE's default), in the
        # incremental form so that its limit rolling_strength * R * Fn is irreversible.
        law.always_use_moment_law = True
        law.useIncrementalForm = True
    O.dt = P['timestep_safety'] * utils.PWaveTimeStep()
    ip2.setCohesionNow = True
    advance(1)
    # YADE clears setCohesionNow only when its Ip2 runs again at a later step. An expanded packing
    # (density_by_H, genesis_porosity) has no contact in the step above, so the flag would stay set
    # and the next step would give every bond made below the material's zero cohesion: all of them
    # broke at once in a tension test, which has no platens to touch the discs.
    ip2.setCohesionNow = False

    # Ig2_Sphere_Sphere_ScGeom6D of YADE 2023.02a ignores interactionDetectionFactor, so the pairs
    # within the bonding gap are created explicitly (YADE creates them with the current Ip2 functors).
    ip2.setCohesionOnNewContacts = True
    for i, j in near_pairs(P['bond_gap_factor']):
        utils.createInteraction(i, j)
    ip2.setCohesionOnNewContacts = False
    class_factor = {FINE: P['fine_stiffness_factor'], COARSE: 1.0}

    # Bond strength = nominal * binder dilution (S_ref / S(H))^n * fine_bond_strength_factor if the bond
    # touches a fine disc (types II and III) * the bond's Weibull factor; tensile and cohesion alike.
    bonded = [i for i in O.interactions if i.isReal and is_disc_pair(i)]
    strength_factor = weibull_factors([(min(i.id1, i.id2), max(i.id1, i.id2)) for i in bonded],
                                      P['bond_strength_weibull_modulus'], P['bond_strength_seed'])
    intact, bond_rows = set(), []
    for i in bonded:
        key = (min(i.id1, i.id2), max(i.id1, i.id2))
        r1, r2 = O.bodies[i.id1].shape.radius, O.bodies[i.id2].shape.radius
        fa, fb = class_factor[disc_class[i.id1]], class_factor[disc_class[i.id2]]
        factor = P['binder_dilution_factor'] * strength_factor[key]
        if FINE in (disc_class[i.id1], disc_class[i.id2]):
            factor *= P['fine_bond_strength_factor']
        tensile, cohesion = P['bond_tensile_Pa'] * factor, P['bond_cohesion_Pa'] * factor
        if P['bond_model'] == 'parallel':
            # PFC's parallel bond beside the linear contact, its own area 2 Rb t and stiffness
            # E_b / (R1 + R2) per unit area (docs/parallel-bond.md)
            pbonds[key] = install_parallel_bond(i, r1, r2, 2.0 * fa * fb / (fa + fb), tensile, cohesion)
            area = pbonds[key][AREA]
        else:
            shape = (2.0 * fa * fb / (fa + fb)) * 2.0 * min(r1, r2) * THICKNESS / (r1 + r2)
            i.phys.kn = (P['contact_modulus_Pa'] + P['bond_modulus_Pa']) * shape
            i.phys.ks = (P['contact_modulus_Pa'] / P['contact_kn_over_ks']
                         + P['bond_modulus_Pa'] / P['bond_kn_over_ks']) * shape
            if P['rolling_resistance']:
                i.phys.kr = P['rolling_stiffness'] * i.phys.ks * r1 * r2
            area = 2.0 * min(r1, r2) * THICKNESS if P['bond_area_pfc2d'] else min(r1, r2) ** 2
            i.phys.normalAdhesion = tensile * area
            i.phys.shearAdhesion = cohesion * area
            i.phys.unp = i.geom.penetrationDepth
            i.phys.cohesionBroken = False
        intact.add(key)
        bond_rows.append((key[0], key[1], area, tensile, cohesion))
    bond_rows.sort()
    n_bonds_initial = len(intact)
    released_contacts = sum(1 for rec in pbonds.values() if rec[UR] > 0)
    if P['bond_model'] == 'parallel':
        O.engines = O.engines + [PyRunner(command='update_parallel_bonds()', label='pbond_runner',
                                          iterPeriod=P['pbond_update_interval'])]
    if target_porosity is not None:
        # The mould's overlaps pushed during the bonding step: start at rest. An expanded packing had
        # no contact for the time stepper to size the timestep by, so size it by the bonds (each
        # disc's mass over the sum of its bonds' normal stiffness) until the stepper's next update.
        stiffness = dict.fromkeys(discs, 0.0)
        for i in bonded:
            stiffness[i.id1] += i.phys.kn
            stiffness[i.id2] += i.phys.kn
        O.dt = min(O.dt, P['timestep_safety'] * min(math.sqrt(O.bodies[k].state.mass / s)
                                                    for k, s in stiffness.items() if s > 0))
        stepper.previousDt = O.dt   # the stepper puts this back every step between its updates
        for i in discs:
            O.bodies[i].state.vel, O.bodies[i].state.angVel = Vector3(0, 0, 0), Vector3(0, 0, 0)
    # Density scaling: the timestep of true masses now, times density_scaling; each disc's inertia
    # follows its contacts' stiffness from here on (1: true masses and YADE's own timestep).
    target_dt = P['density_scaling'] * O.dt
    set_density_scaling(O.dt, target_dt, stepper.previousDt)
    mean_diameter = 2.0 * sum(O.bodies[i].shape.radius for i in discs) / len(discs)
    effective_density = inertial_density()
    side_band = P['grip_height_m']
    left_side = [i for i in discs if O.bodies[i].state.pos[0] - O.bodies[i].shape.radius < X_LO + side_band]
    right_side = [i for i in discs if O.bodies[i].state.pos[0] + O.bodies[i].shape.radius > X_HI - side_band]
    side_gap0 = mean_x(right_side) - mean_x(left_side)
    particle_rows = [(i, disc_class[i], O.bodies[i].state.pos[0], O.bodies[i].state.pos[1],
                      O.bodies[i].shape.radius) for i in discs]

    vtk_taken, vtk_state = {}, {}   # label (or 'step<iter>') -> iter; iter -> recorded state
    breaks = []
    snapshots, snapshot_strain = {'bonded': contact_rows()}, {'bonded': 0.0}
    vtk_snapshot('bonded', 0.0)
    pending_levels = sorted(P['snapshot_stresses_Pa'])
    ref = measure()
    set_gauge({i: (O.bodies[i].state.pos[0], O.bodies[i].state.pos[1]) for i in discs
               if abs(O.bodies[i].state.pos[0] - X_MID) < 0.5 * P['gauge_fraction'] * W0
               and abs(O.bodies[i].state.pos[1] - Y_MID) < 0.5 * P['gauge_fraction'] * H0})
    curve = []
    peak_load, peak_rows, peak_rows_load, stop_reason = -float('inf'), None, 0.0, 'max_axial_strain'
    peak_strain = 0.0

    loading_rate = P['strain_rate_per_s'] * P['fast_rate_factor']
    rate_switch = None   # (iter, axial strain) where the platen slowed to the test's rate
    set_rate(loading_rate)
    records = 0
    bonds_at_loading = len(intact)
    vtk_next = O.iter + P['vtk_every'] if P['vtk_every'] else float('inf')
    min_breaks_post_peak = max(1, int(0.01 * n_bonds_initial))
    loaded_s, loading_from_iter = 0.0, O.iter
    loop_start = time.time()


# The fast start ends once this many bonds have broken: damage, not elasticity, needs the slow rate.
slow_down_after = max(1, int(math.ceil(P['fast_rate_until_broken'] * n_bonds_initial)))
while True:
    advance(P['record_interval'])
    eps_a, eps_l, s_axial, s_lateral = measure()
    eps_a, eps_l = eps_a - ref[0], eps_l - ref[1]
    check_finite(eps_a, eps_l, s_axial, s_lateral)
    records += 1
    if records % P['scan_every_records'] == 0:
        scan_bonds(eps_a)
        effective_density = inertial_density()
        if rate_switch is None and bonds_at_loading - len(intact) >= slow_down_after:
            rate_switch, loading_rate = (O.iter, eps_a), P['strain_rate_per_s']
            set_rate(loading_rate)
    load = LOAD_SIGN * (s_axial - s_lateral)
    unbalanced = utils.unbalancedForce()
    inertial = inertial_number(max(abs(s_axial), abs(s_lateral)))
    g_a, g_l = gauge_strain()
    curve.append((O.iter, O.time, eps_a, eps_l, g_a, g_l, s_axial, s_lateral, unbalanced,
                  inertial, n_bonds_initial - len(intact)))
    vtk_snapshot_if_due(eps_a)
    while pending_levels and LOAD_SIGN * s_axial >= pending_levels[0]:
        label = 's%gMPa' % (pending_levels.pop(0) / 1e6)
        snapshots[label], snapshot_strain[label] = contact_rows(), eps_a
        vtk_snapshot(label, eps_a)
    if load > peak_load:
        # the peak snapshot is the last one taken while rising, within 2% of the peak load; no
        # bond breaks far below the peak, so snapshots wait for the first break (they are costly)
        if peak_rows is None or (load > 1.02 * peak_rows_load and len(intact) < bonds_at_loading):
            peak_rows, peak_rows_load, snapshot_strain['peak'] = contact_rows(), load, eps_a
            vtk_snapshot('peak', eps_a)
        peak_load, peak_strain = load, abs(eps_a)
    elif (bonds_at_loading - len(intact) >= min_breaks_post_peak
          and abs(eps_a) >= P['min_strain_for_stop'] and peak_load >= min_peak_load
          and abs(eps_a) >= (1.0 + P['post_peak_strain_window']) * peak_strain
          and load < (1.0 - P['post_peak_drop']) * peak_load):
        # post-peak only once bonds have broken while loading, the specimen has strained, a
        # confined one carries a failure's deviator and the drop has lasted: load noise at the
        # start is no peak, and a specimen that regains its load after a local break (an intact
        # one reloads within about post_peak_drop x its peak strain) has not failed
        stop_reason = 'post_peak_drop'
        break
    if abs(eps_a) >= P['max_axial_strain']:
        break
    if records % P['checkpoint_records'] == 0:
        checkpoint()
    if records % P['progress_records'] == 0:   # after the checkpoint it may report
        progress({'stage': 'loading', 'steps': O.iter, 'axial_strain': eps_a, 'load_Pa': load,
                  'peak_Pa': peak_load, 'max_axial_strain': P['max_axial_strain']})
loaded_s += time.time() - loop_start
scan_bonds(eps_a)
snapshots['peak'] = peak_rows
snapshots['end'], snapshot_strain['end'] = contact_rows(), eps_a
vtk_snapshot('end', eps_a)

write_csv('particles.csv', ['id', 'class', 'x_m', 'y_m', 'r_m'], particle_rows)
write_csv('bonds_raw.csv', ['id1', 'id2', 'area_m2', 'tensile_strength_Pa', 'cohesion_Pa'], bond_rows)
write_csv('curve_raw.csv', ['iter', 'time_s', 'axial_strain', 'lateral_strain', 'gauge_axial_strain',
                            'gauge_lateral_strain', 'sigma_axial_Pa', 'sigma_lateral_Pa',
                            'unbalanced_force', 'inertial_number', 'bonds_broken_scanned'], curve)
write_csv('breaks_raw.csv', ['id1', 'id2', 'mode', 'iter', 'time_s', 'axial_strain', 'x_m', 'y_m'],
          breaks)
for label, rows in snapshots.items():
    write_csv('contacts_raw_%s.csv' % label,
              ['id1', 'id2', 'r1_m', 'r2_m', 'x_m', 'y_m', 'fn_N', 'bonded'], rows)
write_vtk_raw()
with open('summary.json', 'w') as f:
    json.dump({'steps': O.iter, 'timestep_s': O.dt, 'stop_reason': stop_reason,
               'n_bonds_initial': n_bonds_initial, 'porosity_at_bonding': porosity_at_bonding,
               'released_contacts': released_contacts,
               'engine': 'yade', 'engine_version': version,
               'width_m': W0, 'height_m': H0, 'thickness_m': THICKNESS, 'gauge_discs': len(gauge_ref),
               'snapshots': sorted(snapshots), 'snapshot_strain': snapshot_strain,
               'effects': effect_record(),
               'density_scaling': P['density_scaling'], 'loading_timestep_s': target_dt,
               'rate_switch_iter': rate_switch and rate_switch[0],
               'rate_switch_axial_strain': rate_switch and rate_switch[1],
               # this process's wall time; the loading loop's steps and wall time (over every
               # process that ran it: checkpoints excluded); the iteration this process resumed at
               'wall_time_s': time.time() - process_start, 'loading_wall_s': loaded_s,
               'loading_steps': O.iter - loading_from_iter, 'resumed_at_iter': resumed_at_iter,
               'checkpoints': checkpoint_timing['checkpoints'],
               'checkpoint_wall_s': checkpoint_timing['checkpoint_wall_s']}, f, indent=1)
with open('echo.json', 'w') as f:
    json.dump(P, f, indent=1, sort_keys=True)
if os.path.exists(CHECKPOINT):
    os.remove(CHECKPOINT)   # the outputs are written: the checkpoint has served
print('RFCA_DECK_COMPLETE')

