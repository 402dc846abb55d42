# rfca deck for YADE: 'layered filling and compaction'
# Rendered by rfca '0.2.0'. Rerun it by hand in this directory with
#     unshare -rn yade -n -x 'specimen.py'
# (unshare -rn gives YADE a private network namespace, so its built-in Python and XMLRPC
# servers cannot be reached). Every value below is SI: m, Pa, N, kg, s, rad.
# Exit codes: 0 done, 1 Python error, 3 the simulation produced NaN, 4 a disc escaped.
import csv
import json
import math
import os
import sys

P = {
    'check_interval': 20,
    'compaction_dt_factor': 10.0,
    'compaction_max_steps': 100000,
    'compaction_step_fraction': 0.01,
    'compaction_stiffness_factor': 0.1,
    'compaction_stress_Pa': 500000.0,
    'density_kg_m3': 2500.0,
    'ks_over_kn': 0.8333333333333334,
    'local_damping': 0.7,
    'max_fill_height_m': 0.01427530382490981,
    'platen_friction_rad': 0.0,
    'porosity': 0.16,
    'relax_steps': 4000,
    'rolling_resistance': False,
    'rolling_stiffness': 0.25,
    'rolling_strength': 0.1,
    'seating_checkpoint_steps': 2000,
    'seating_max_steps': 40000,
    'seating_stress_Pa': 50000.0,
    'servo_gain': 0.5,
    'servo_interval': 2,
    'thickness_m': 0.001,
    'timestep_safety': 0.5,
    'unbalanced_tol': 0.01,
    'wall_half_thickness_m': 0.0027,
    'width_m': 0.012,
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



# Layered filling and compaction (paper section 3.1): each layer's loose discs (loose.csv) are
# dropped into a fill box above the specimen, and the top wall compacts them until the solid area
# below it reaches the target porosity, or the wall stress reaches the compaction cap. Contacts are
# frictionless, unbonded and softer (compaction_stiffness_factor) while compacting, so the packing
# can densify in few steps; the true stiffness is restored before the packing is seated.
# After each layer, and every seating_checkpoint_steps of the seating, the build checkpoints
# (save_checkpoint): a resumed build equals an uninterrupted one to the byte.
import time
W = P['width_m']
loose = read_csv('loose.csv')
layers = sorted({int(row['layer']) for row in loose})
checkpoint_timing = {'checkpoints': 0, 'checkpoint_wall_s': 0.0, 'started': time.time()}


def scale_stiffness(factor):
    """Scale the stiffness of every material and every existing contact by ``factor``."""
    for material in O.materials:
        material.young *= factor
    for i in O.interactions:
        if i.isReal:
            i.phys.kn *= factor
            i.phys.ks *= factor
            i.phys.kr *= factor
            i.phys.ktw *= factor


def mass_scaling(dt, target_dt):
    """Mass scaling (YADE's densityScaling) for this geometric stage only: every disc gets the
    timestep target_dt (compaction_dt_factor times the finest disc's); the test stage uses true
    masses."""
    O.dt = dt
    stepper.targetDt = target_dt
    stepper.densityScaling = True
    newton.densityScaling = True
    stepper.timeStepUpdateInterval = 1   # scaled masses must follow every new contact


def resume():
    """Continue from the checkpoint: the simulation (bodies, contacts, materials as soft or stiff
    as saved, labelled engines) and the deck's own state, which this sets as globals."""
    global materials, top, solid_area, layer_log, seating_steps, threads
    saved = load_checkpoint()
    threads = max(saved['threads'], O.numThreads)   # the most any part of the build ran on
    materials = {FINE: saved['materials'][0], COARSE: saved['materials'][1]}
    top = saved['top']
    mass_scaling(saved['dt'], saved['target_dt'])   # not all of it is kept by O.save
    solid_area, layer_log = saved['solid_area'], saved['layer_log']
    seating_steps = saved['seating_steps']


def checkpoint():
    """Save the simulation with the deck's state, then go on from the reloaded file exactly as a
    rerun would."""
    started = time.time()
    save_checkpoint({
        'layer_log': layer_log, 'solid_area': solid_area, 'top': top, 'dt': O.dt,
        'target_dt': stepper.targetDt, 'materials': [materials[FINE], materials[COARSE]],
        'seating_steps': seating_steps, 'threads': threads})
    resume()
    checkpoint_timing['checkpoints'] += 1
    checkpoint_timing['checkpoint_wall_s'] += time.time() - started


if os.path.exists(CHECKPOINT):
    resume()
    progress({'stage': 'resumed', 'layer': len(layer_log), 'layers': len(layers),
              'seating_steps': seating_steps, 'iter': O.iter})
else:
    materials, wall_material = make_materials(0.0, False)
    tall = 4.0 * P['max_fill_height_m'] * len(layers)
    add_wall((0.5 * W, -WALL_HALF, 0), (0.5 * W + 2 * WALL_HALF, WALL_HALF, WALL_HALF), wall_material)
    top = add_wall((0.5 * W, 0.0, 0), (0.5 * W + 2 * WALL_HALF, WALL_HALF, WALL_HALF), wall_material)
    for x in (-WALL_HALF, W + WALL_HALF):   # the side walls
        add_wall((x, 0.5 * tall, 0), (WALL_HALF, 0.5 * tall, WALL_HALF), wall_material)
    install_engines()
    # The wall's steps needed scale with stiffness / stress: a softer packing yields in fewer steps.
    scale_stiffness(P['compaction_stiffness_factor'])
    solid_area, layer_log, seating_steps, threads = 0.0, [], None, O.numThreads


def top_face():
    return O.bodies[top].state.pos[1] - WALL_HALF


def top_stress():
    return abs(wall_force(top, 1)) / (W * THICKNESS)


def set_top(y_face):
    O.bodies[top].state.pos = Vector3(0.5 * W, y_face + WALL_HALF, 0)


def relax(max_steps):
    """Let the packing settle with the walls at rest."""
    O.bodies[top].state.vel = Vector3(0, 0, 0)
    for _ in range(max_steps // P['check_interval']):
        advance(P['check_interval'])
        if utils.unbalancedForce() < P['unbalanced_tol']:
            break


def compact(stress, stop_height, max_steps):
    """Servo the top wall towards ``stress`` (Pa) but not below ``stop_height``; returns why it
    stopped: 'target_porosity' (the wall reached stop_height), 'stress_cap' (the packing holds the
    stress at rest) or 'step_cap'. The servo, not a speed limit, keeps the wall from ramming the
    loose discs: it backs off whenever their resistance, static or dynamic, exceeds the stress.
    Each interval runs at the speed set from the forces of the interval before (the wall's saved
    velocity after a checkpoint, whose reload has no forces yet)."""
    for _ in range(max_steps // P['servo_interval']):
        if top_face() <= stop_height:
            return 'target_porosity'
        advance(P['servo_interval'])
        check_finite(top_stress())
        if abs(top_stress() - stress) < 0.05 * stress and utils.unbalancedForce() < P['unbalanced_tol']:
            return 'stress_cap'
        error = stress * W * THICKNESS - wall_force(top, 1)
        v = servo_velocity(error, wall_stiffness(top), P['servo_interval'], MAX_STEP)
        # land on the target height: slow down over the last 200 steps' worth of travel
        v = min(v, max(0.05 * MAX_STEP / O.dt, (top_face() - stop_height) / (200 * O.dt)))
        O.bodies[top].state.vel = Vector3(0, -v, 0)
    return 'step_cap'


# The wall's largest step is a fraction of the area-weighted mean radius, the grain size that
# carries its load (the finest radius would make a paper-size specimen take ~9x the steps).
R_LOAD = sum(float(row['r_m']) ** 3 for row in loose) / sum(float(row['r_m']) ** 2 for row in loose)
MAX_STEP = P['compaction_step_fraction'] * R_LOAD
for layer in layers[len(layer_log):]:
    rows = [row for row in loose if int(row['layer']) == layer]
    base = top_face() if layer else 0.0
    fill_height = float(rows[0]['fill_height_m'])
    set_top(base + fill_height)
    for row in rows:
        add_disc(float(row['x_m']), base + float(row['y_m']), float(row['r_m']),
                 materials[int(row['class'])])
        solid_area += math.pi * float(row['r_m']) ** 2
    target = solid_area / ((1.0 - P['porosity']) * W)
    if layer == layers[0]:
        dt = P['timestep_safety'] * utils.PWaveTimeStep()
        mass_scaling(dt, P['compaction_dt_factor'] * dt)
    advance(1)
    reason = compact(P['compaction_stress_Pa'], target, P['compaction_max_steps'])
    relax(P['relax_steps'])
    layer_log.append({'layer': layer, 'target_height_m': target, 'reached_height_m': top_face(),
                      'stop': reason, 'wall_stress_Pa': top_stress(), 'iter': O.iter})
    checkpoint()
    progress({'stage': 'compaction', 'layer': len(layer_log), 'layers': len(layers), 'iter': O.iter})

# Seat the packing at a small stress so that every disc belongs to the contact network: a packing
# looser than its jamming point would otherwise float apart and could not be bonded. The true
# stiffness is restored first, so the packing springs back from the soft stage's overlaps.
# It runs in chunks with a checkpoint after each: the same steps as in one go, but a paper-size
# seating (hours) resumes where it was stopped.
seating = P['seating_stress_Pa']
if seating_steps is None:   # not resumed mid-seating: the saved stiffness is still the soft one
    scale_stiffness(1.0 / P['compaction_stiffness_factor'])
    seating_steps = 0
seating_stop = 'step_cap'
while seating_steps < P['seating_max_steps']:
    chunk = min(P['seating_checkpoint_steps'], P['seating_max_steps'] - seating_steps)
    start = O.iter
    seating_stop = compact(seating, 0.0, chunk)
    seating_steps += O.iter - start
    if seating_stop != 'step_cap' or seating_steps >= P['seating_max_steps']:
        break
    record = {'stage': 'seating', 'steps': seating_steps, 'max_steps': P['seating_max_steps'],
              'wall_stress_Pa': top_stress(), 'seating_stress_Pa': seating, 'iter': O.iter}
    checkpoint()   # its reload has no forces: the wall stress is read before
    progress(record)
O.bodies[top].state.vel = Vector3(0, 0, 0)
discs = disc_ids()
escaped = [i for i in discs if not (0.0 <= O.bodies[i].state.pos[0] <= W
                                    and 0.0 <= O.bodies[i].state.pos[1] <= top_face())]
if escaped:
    print('RFCA_ESCAPED %d disc(s) left the compaction box, e.g. #%d' % (len(escaped), escaped[0]))
    sys.exit(4)
write_csv('packing.csv', ['id', 'class', 'x_m', 'y_m', 'r_m'],
          [(i, FINE if O.bodies[i].material.label == 'fine' else COARSE,
            O.bodies[i].state.pos[0], O.bodies[i].state.pos[1], O.bodies[i].shape.radius)
           for i in discs])
with open('packing.json', 'w') as f:
    # width and height of the compaction box; the test decks place their platens at the discs' extent
    json.dump({'width_m': W, 'height_m': top_face(), 'steps': O.iter,
               'wall_stress_Pa': top_stress(), 'seating_stress_Pa': seating,
               'seating_stop': seating_stop, 'seating_steps': seating_steps,
               'unbalanced_force': utils.unbalancedForce(),
               'layers': layer_log, 'engine_version': version, 'threads': threads,
               # this process's wall time and the part its checkpoints (save and reload) took
               'wall_s': time.time() - checkpoint_timing['started'],
               'checkpoints': checkpoint_timing['checkpoints'],
               'checkpoint_wall_s': checkpoint_timing['checkpoint_wall_s']}, f, indent=1)
with open('echo.json', 'w') as f:
    json.dump(P, f, indent=1, sort_keys=True)
if os.path.exists(CHECKPOINT):
    os.remove(CHECKPOINT)   # the packing is written: the checkpoint has served
print('RFCA_DECK_COMPLETE')

