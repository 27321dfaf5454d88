#!/usr/bin/env python3
"""Writes the example inputs of calib/testdata: the thesis frame (Table 1)
and probe (Table 2), and synthetic observations of the frame by two
Pi-camera-V2-like cameras (the same rig as calib/test_rig.cc, seeded noise)."""
import json, math, random

FRAME = [(1, 114.2, 11.4, -36.0), (2, 267.4, 10.6, -37.3), (3, 421.2, 11.4, -35.8),
         (4, 121.9, -16.2, 23.4), (5, 274.3, -15.7, 22.8), (6, 418.2, -16.0, 24.0),
         (7, 123.2, -18.9, 60.4), (8, 272.9, -20.3, 58.4), (9, 419.3, -20.4, 61.5),
         (10, 119.1, -49.0, 98.37), (11, 270.2, -48.7, 98.3), (12, 423.4, -48.6, 99.1)]
K = [[1400.0, 0.0, 963.5], [0.0, 1401.5, 538.2], [0.0, 0.0, 1.0]]
DIST = [0.14, -0.32, 0.0009, -0.0006, 0.15]
TARGET = (270.0, -20.0, 30.0)

def sub(a, b): return [a[i] - b[i] for i in range(3)]
def cross(a, b): return [a[1]*b[2]-a[2]*b[1], a[2]*b[0]-a[0]*b[2], a[0]*b[1]-a[1]*b[0]]
def unit(a):
    n = math.sqrt(sum(x*x for x in a)); return [x / n for x in a]
def dot(a, b): return sum(a[i]*b[i] for i in range(3))

def look_at(centre):
    z = unit(sub(TARGET, centre)); x = unit(cross(z, [0, 0, 1])); y = cross(z, x)
    R = [x, y, z]; t = [-dot(r, centre) for r in R]
    return R, t

def project(R, t, p):
    c = [dot(R[i], p) + t[i] for i in range(3)]
    x, y = c[0] / c[2], c[1] / c[2]
    k1, k2, p1, p2, k3 = DIST
    r2 = x*x + y*y; rad = 1 + r2*(k1 + r2*(k2 + r2*k3))
    xd = x*rad + 2*p1*x*y + p2*(r2 + 2*x*x); yd = y*rad + p1*(r2 + 2*y*y) + 2*p2*x*y
    return K[0][0]*xd + K[0][2], K[1][1]*yd + K[1][2]

def write(name, obj):
    with open(name, "w") as f: json.dump(obj, f, indent=2); f.write("\n")

rng = random.Random(2026)
write("frame.json", {"points": [{"id": i, "xyz": [x, y, z]} for i, x, y, z in FRAME]})
write("tool.json", {"name": "probe", "markers": [
    {"id": 1, "xyz": [0, 126.617, 16.553]}, {"id": 2, "xyz": [0, 177.277, 16.553]},
    {"id": 3, "xyz": [-29.88, 226.424, 16.553]}, {"id": 4, "xyz": [29.403, 262.097, 16.553]}],
    "tip": [0, 0, 0]})
for name, az in (("left", -30.0), ("right", 30.0)):
    a, el = math.radians(az), math.radians(35.0)
    d = [math.sin(a)*math.cos(el), math.cos(a)*math.cos(el), math.sin(el)]
    centre = [TARGET[i] + 1000.0 * d[i] for i in range(3)]
    R, t = look_at(centre)
    pts = []
    for i, x, y, z in FRAME:
        u, v = project(R, t, (x, y, z))
        pts.append({"id": i, "u": round(u + rng.gauss(0, 0.3), 3), "v": round(v + rng.gauss(0, 0.3), 3)})
    write(name + ".obs.json", {"camera": name, "width": 1920, "height": 1080, "points": pts})
    write(name + ".cam.json", {"name": name, "width": 1920, "height": 1080, "K": K, "dist": DIST, "rms_px": 0.2})
# Registration example: six CT fiducials and the same points "touched" in
# world (a rotation of 20 deg about z, a shift, 0.3 mm noise).
ang = math.radians(20.0)
ct, world = [], []
for i, (x, y, z) in enumerate([(0, 0, 0), (120, 10, 5), (10, 130, -8), (100, 120, 60), (-40, 60, 90), (60, -50, 40)], 1):
    ct.append({"id": i, "xyz": [x, y, z]})
    wx = math.cos(ang)*x - math.sin(ang)*y + 250.0 + rng.gauss(0, 0.3)
    wy = math.sin(ang)*x + math.cos(ang)*y - 20.0 + rng.gauss(0, 0.3)
    wz = z + 30.0 + rng.gauss(0, 0.3)
    world.append({"id": i, "xyz": [round(wx, 3), round(wy, 3), round(wz, 3)]})
write("ct_points.json", {"points": ct})
write("world_points.json", {"points": world})
