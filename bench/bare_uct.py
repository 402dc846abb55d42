# A bare YADE script for bench/deck_vs_bare.py: the same discs, bonds and engines as rfca's UCT
# deck in the run directory it is started in, loaded for a given number of steps with one
# O.run(n, True), and none of rfca's recording. Usage: yade -n -x bare_uct.py STEPS
import csv, json, math, sys, time

steps = int(sys.argv[1])
P = json.load(open('echo.json'))
rows = list(csv.DictReader(open('particles.csv')))   # the deck's discs, in its id order
common = dict(poisson=P['ks_over_kn'], frictionAngle=P['friction_rad'], density=P['density_kg_m3'],
              isCohesive=True)
# YADE's own bond strengths (cohesion * min(R)^2), scaled to the same bond forces for mean radii
r_mean = {c: sum(float(r['r_m']) for r in rows if r['class'] == c) / max(1, sum(r['class'] == c for r in rows))
          for c in ('0', '1')}
mats = [O.materials.append(CohFrictMat(young=P[k], normalCohesion=P['bond_tensile_Pa'] * 2 * P['thickness_m'] / r_mean[c],
                                       shearCohesion=P['bond_cohesion_Pa'] * 2 * P['thickness_m'] / r_mean[c], **common))
        for k, c in (('young_fine_Pa', '0'), ('young_coarse_Pa', '1'))]
wall = O.materials.append(CohFrictMat(young=P['young_coarse_Pa'], poisson=P['ks_over_kn'],
                                      frictionAngle=0, isCohesive=False))
x = [float(r['x_m']) for r in rows]; y = [float(r['y_m']) for r in rows]; rad = [float(r['r_m']) for r in rows]
ylo = min(a - b for a, b in zip(y, rad)); yhi = max(a + b for a, b in zip(y, rad))
xmid = 0.5 * (min(a - b for a, b in zip(x, rad)) + max(a + b for a, b in zip(x, rad)))
wh = P['wall_half_thickness_m']; w = max(x) - min(x)
bottom = O.bodies.append(utils.box((xmid, ylo - wh, 0), (w, wh, wh), fixed=True, material=wall))
top = O.bodies.append(utils.box((xmid, yhi + wh, 0), (w, wh, wh), fixed=True, material=wall))
for r in rows:
    b = utils.sphere((float(r['x_m']), float(r['y_m']), 0), float(r['r_m']), material=mats[int(r['class'])])
    b.state.blockedDOFs = 'zXY'
    O.bodies.append(b)
O.engines = [ForceResetter(), InsertionSortCollider([Bo1_Sphere_Aabb(), Bo1_Box_Aabb()]),
             InteractionLoop([Ig2_Sphere_Sphere_ScGeom6D(), Ig2_Box_Sphere_ScGeom6D()],
                             [Ip2_CohFrictMat_CohFrictMat_CohFrictPhys(setCohesionNow=True,
                                                                        setCohesionOnNewContacts=True, label='ip2')],
                             [Law2_ScGeom6D_CohFrictPhys_CohesionMoment()]),
             GlobalStiffnessTimeStepper(timestepSafetyCoefficient=P['timestep_safety'], timeStepUpdateInterval=50),
             NewtonIntegrator(damping=P['local_damping'])]
O.dt = P['timestep_safety'] * utils.PWaveTimeStep()
O.step()
for r in csv.DictReader(open('contacts_raw_bonded.csv')):   # the deck's bonds, gap pairs included
    i, j = int(r['id1']), int(r['id2'])
    if not (O.interactions.has(i, j) and O.interactions[i, j].isReal):
        utils.createInteraction(i, j)
ip2.setCohesionOnNewContacts = False
for i in O.interactions:   # bonds stress-free at creation, as in the deck
    if i.isReal:
        i.phys.unp = i.geom.penetrationDepth
O.bodies[top].state.vel = Vector3(0, -P['strain_rate_per_s'] * (yhi - ylo), 0)
t0 = time.time()
O.run(steps, True)
print('BARE_RESULT', json.dumps({'steps': steps, 'seconds': time.time() - t0, 'n_particles': len(rows)}))
