# The reference lattice, for bench/deck_vs_bare.py: a bonded lattice of N equal discs
# (CohFrictMat, ScGeom6D, CohFrictPhys, CohesionMoment, local damping 0.7), square (four bonds per
# inner disc) or hexagonal (six), between two platens, the top one moving down, stepped STEPS
# times in one O.run(n, True) with nothing recorded.
# Usage: yade -n -x bare_lattice.py N STEPS [square|hex]
import json, math, sys, time

n, steps = int(sys.argv[1]), int(sys.argv[2])
hexagonal = len(sys.argv) > 3 and sys.argv[3] == 'hex'
side, r = int(math.ceil(math.sqrt(n))), 1.25e-4   # the paper's fine radius
pitch = math.sqrt(3) * r if hexagonal else 2 * r   # between rows
disc = O.materials.append(CohFrictMat(young=1e8, poisson=0.5, frictionAngle=0.5, density=2650,
                                      isCohesive=True, normalCohesion=1e6, shearCohesion=1e6))
wall = O.materials.append(CohFrictMat(young=1e8, poisson=0.5, frictionAngle=0, isCohesive=False))
for k in range(n):
    row = k // side
    shift = r if hexagonal and row % 2 else 0.0
    b = utils.sphere(((2 * (k % side) + 1) * r + shift, r + row * pitch, 0), r, material=disc)
    b.state.blockedDOFs = 'zXY'
    O.bodies.append(b)
width, height = 2 * r * side + r, 2 * r + pitch * (math.ceil(n / side) - 1)
O.bodies.append(utils.box((width / 2, -r, 0), (width, r, r), fixed=True, material=wall))
top = O.bodies.append(utils.box((width / 2, height + r, 0), (width, r, r), fixed=True, material=wall))
O.engines = [ForceResetter(), InsertionSortCollider([Bo1_Sphere_Aabb(aabbEnlargeFactor=1.01), Bo1_Box_Aabb()]),
             InteractionLoop([Ig2_Sphere_Sphere_ScGeom6D(interactionDetectionFactor=1.01), Ig2_Box_Sphere_ScGeom6D()],
                             [Ip2_CohFrictMat_CohFrictMat_CohFrictPhys(setCohesionNow=True)],
                             [Law2_ScGeom6D_CohFrictPhys_CohesionMoment()]),
             GlobalStiffnessTimeStepper(timestepSafetyCoefficient=0.5, timeStepUpdateInterval=50),
             NewtonIntegrator(damping=0.7)]
O.dt = 0.5 * utils.PWaveTimeStep()
O.step()
bonds = sum(1 for i in O.interactions if i.isReal and i.id1 < n and i.id2 < n)
O.bodies[top].state.vel = Vector3(0, -0.4 * height, 0)
t0 = time.time()
O.run(steps, True)
print('BARE_RESULT', json.dumps({'steps': steps, 'seconds': time.time() - t0, 'n_particles': n,
                                 'bonds_per_disc': 2.0 * bonds / n}))
