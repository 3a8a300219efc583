"""A gantry crane: a 120 kg trolley on a rail, driven through a force amplifier, carrying a hanging load.

A user's rig for pendid, written only with its public API (``pendid models rig.py`` shows it).
x'' and phi'' solve the Lagrange equations M(q) q'' = rhs, phi = 0 hanging down.
"""

import casadi as ca

from pendid.models import ModelBuilder


def build():
    b = ModelBuilder("gantry_crane", "trolley on a rail with a hanging load, force amplifier input")
    x, phi = b.state("x", "m", "trolley position"), b.state("phi", "rad", "load angle, 0 hanging down")
    v, w = b.state("x_dot", "m/s", "trolley velocity"), b.state("phi_dot", "rad/s", "load angular velocity")
    u = b.input("u", "V", "amplifier command")
    M = b.parameter("M", 100.0, 20.0, 500.0, "kg", "trolley datasheet (100 kg)", "trolley and motor mass")
    m = b.parameter("m", 20.0, 0.5, 200.0, "kg", "weighed load", "load mass")
    l = b.parameter("l", 0.9, 0.2, 3.0, "m", "rope length, tape measure", "pivot to load's centre of mass")
    Kf = b.parameter("Kf", 60.0, 10.0, 200.0, "N/V", "amplifier and motor datasheet", "force per volt")
    B = b.parameter("B", 150.0, 0.0, 2000.0, "N s/m", "guess", "viscous friction of the trolley")
    Bp = b.parameter("Bp", 0.5, 0.0, 50.0, "N m s/rad", "guess", "rope pivot damping")
    f_x = b.joint("trolley", position="x", velocity="x_dot", unit="N", description="trolley on its rail")
    f_phi = b.joint("rope", position="phi", velocity="phi_dot", unit="N m", description="rope pivot")
    c, s, g = ca.cos(phi), ca.sin(phi), 9.81
    mass = ca.vertcat(ca.horzcat(M + m, m * l * c), ca.horzcat(m * l * c, m * l**2))
    rhs = ca.vertcat(Kf * u - B * v + m * l * s * w**2 + f_x, -m * g * l * s - Bp * w + f_phi)
    acc = ca.solve(mass, rhs)
    b.ode(x=v, phi=w, x_dot=acc[0], phi_dot=acc[1])
    b.output("x", x, "m", "trolley encoder")
    b.output("phi", phi, "rad", "rope angle encoder")
    b.energy((M + m) * v**2 / 2 + m * l * c * v * w + m * l**2 * w**2 / 2 + m * g * l * (1 - c),
             conservative={"B": 0.0, "Bp": 0.0})
    b.equilibrium("rest", x=[0, 0, 0, 0], u=[0], description="load hanging at rest")
    b.preset("datasheet", {}, source="the parameter table's nominal values", default=True)
    b.preset("empty_hook", {"m": 0.5, "l": 0.3}, source="the hook alone, rope reeled in")
    return b.build()
