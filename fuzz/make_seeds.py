#!/usr/bin/env python3
"""Write the seed corpora of the fuzz targets (fuzz/corpus/<target>/) from real inputs: valid
CANSimple frames, socketcand sessions of both ends, MAVLink payloads and frames a ground
station sends, the shipped config, and the JSON bodies of the HTTP API. Run from the
repository root: `python3 fuzz/make_seeds.py` (stdlib only; rewrites the seed-* files only)."""
import hashlib
import os
import struct

ROOT = os.path.dirname(os.path.abspath(__file__))


def write(target, data):
    d = os.path.join(ROOT, "corpus", target)
    os.makedirs(d, exist_ok=True)
    if isinstance(data, str):
        data = data.encode()
    name = "seed-" + hashlib.sha1(data).hexdigest()[:16]
    with open(os.path.join(d, name), "wb") as f:
        f.write(data)


# --- CANSimple: [id lo, id hi] + data; id = node << 5 | cmd (ODrive firmware 0.6).
f32 = lambda *v: struct.pack("<" + "f" * len(v), *v)
frames = {
    0x01: struct.pack("<IBBBB", 0, 8, 0, 1, 0),  # heartbeat: closed loop, trajectory done
    0x01 | 0x100: struct.pack("<IBBBB", 0x800, 1, 0, 0, 0),
    0x03: struct.pack("<II", 0, 0),  # Get_Error
    0x07: struct.pack("<I", 8) + bytes(4),  # Set_Axis_State closed loop
    0x09: f32(1.25, -0.5),  # encoder estimates
    0x0B: struct.pack("<II", 3, 1),  # controller mode: position, passthrough
    0x0C: f32(0.3) + struct.pack("<hh", 100, -20),  # Set_Input_Pos
    0x0D: f32(2.0, 0.1),
    0x0E: f32(0.5) + bytes(4),
    0x0F: f32(10.0, 20.0),  # limits
    0x14: f32(3.5, 3.4),  # Iq
    0x15: f32(45.0, 60.0),  # temperatures
    0x16: bytes(1),  # reboot
    0x17: f32(24.0, 1.5),  # bus voltage / current
    0x18: bytes(1),  # clear errors
    0x19: f32(0.0) + bytes(4),  # Set_Absolute_Position
    0x1A: f32(20.0) + bytes(4),
    0x1B: f32(0.16, 0.32),
    0x1C: f32(0.5, 0.4),  # torques
    0x02: b"",  # estop
}
for node in (0, 3, 5):
    for cmd, data in frames.items():
        can_id = (node << 5) | (cmd & 0x1F)
        write("cansimple_decode", struct.pack("<H", can_id) + data)

# --- socketcand: first byte = TCP read size, then the stream.
server_sessions = [
    "< hi >< ok >< ok >",
    "< hi >< ok >< ok >< frame 021 1700000000.123456 0000000008000000 >"
    "< frame 029 1700000000.128000 0000A03F000000BF >",
    "< frame 034 23.000500 0000604000005940 >< echo >",
    "< error no such CAN interface can1: this server has can0 >",
    "< frame 7FF 1.5 >  < frame 000 0.000001 01 >",
]
for s in server_sessions:
    for cut in (1, 7, 255):
        write("socketcand_client", bytes([cut]) + s.encode())
client_sessions = [
    "< open can0 >< rawmode >",
    "< open can0 >< rawmode >< send 00C 8 9A 99 99 3E 64 00 EC FF >< send 007 8 08 00 00 00 00 00 00 00 >",
    "< echo >< send 018 1 00 >< send 002 0 >",
    "< open can1 >< bcmmode >< add 1 0 123 8 11 22 33 44 55 66 77 88 >",
]
for s in client_sessions:
    for cut in (1, 5, 255):
        write("socketcand_server", bytes([cut]) + s.encode())

# --- MAVLink: selector (index into the target's id list; bit 7 = MAVLink 1) + payload.
IDS = [76, 75, 11, 23, 20, 69, 70, 110]


def sel(msg_id, v1=False):
    return bytes([IDS.index(msg_id) | (0x80 if v1 else 0)])


def command_long(cmd, *p):
    p = list(p) + [0.0] * (7 - len(p))
    return struct.pack("<7fHBBB", *p, cmd, 1, 1, 0)


def command_int(cmd, p1=0.0, p2=0.0, p3=0.0, p4=0.0, x=0, y=0, z=0.0):
    return struct.pack("<4fiifHBBBBB", p1, p2, p3, p4, x, y, z, cmd, 1, 1, 0, 0, 0)


def param_id(name):
    return name.encode().ljust(16, b"\0")


payloads = [
    (76, command_long(400, 1.0)),  # arm
    (76, command_long(400, 0.0, 21196.0)),  # force disarm
    (76, command_long(176, 1.0, 1.0)),  # DO_SET_MODE stand
    (76, command_long(176, 1.0, 4.0)),
    (76, command_long(193, 0.0)),  # pause
    (76, command_long(178, 1.0, 0.2, -1.0)),  # DO_CHANGE_SPEED
    (76, command_long(511, 33.0, 100000.0)),  # SET_MESSAGE_INTERVAL
    (76, command_long(510, 1.0)),
    (76, command_long(512, 435.0, 0.0)),  # REQUEST_MESSAGE AVAILABLE_MODES
    (76, command_long(31000, 1.0)),  # unknown command
    (75, command_int(176, 1.0, 2.0)),
    (75, command_int(400, 1.0)),
    (11, struct.pack("<IBB", 3, 1, 1)),  # SET_MODE walk
    (23, struct.pack("<fBB", 0.8, 1, 1) + param_id("RS_K_MEAN") + bytes([9])),
    (23, struct.pack("<fBB", 5.0, 1, 1) + param_id("WALK_PERIOD") + bytes([9])),
    (20, struct.pack("<hBB", -1, 1, 1) + param_id("STAND_ANGLE")),
    (20, struct.pack("<hBB", 3, 1, 1) + bytes(16)),
    (69, struct.pack("<hhhhHB", 500, 0, 500, -300, 0, 1)),
    (70, struct.pack("<8HBB", 1600, 0, 1700, 0, 0, 0, 0, 0, 1, 1)),
]
ftp = bytearray(251)
ftp[0:2] = struct.pack("<H", 1)
ftp[3] = 4  # OpenFileRO
path = b"@PARAM/param.pck"
ftp[4] = len(path)
ftp[12 : 12 + len(path)] = path
payloads.append((110, bytes([0, 1, 1]) + bytes(ftp)))
ftp2 = bytearray(ftp)
ftp2[3] = 15  # BurstReadFile
ftp2[4] = 239
payloads.append((110, bytes([0, 1, 1]) + bytes(ftp2)))
for msg_id, p in payloads:
    write("mavlink_frames", sel(msg_id) + p)
    write("mavlink_frames", sel(msg_id) + p.rstrip(b"\0"))  # MAVLink 2 trims trailing zeros


def x25(data, crc=0xFFFF):
    for b in data:
        t = b ^ (crc & 0xFF)
        t = (t ^ (t << 4)) & 0xFF
        crc = ((crc >> 8) ^ (t << 8) ^ (t << 3) ^ (t >> 4)) & 0xFFFF
    return crc


CRC_EXTRA = {0: 50, 76: 152, 75: 158, 11: 89, 23: 168, 20: 214, 69: 243, 70: 124}


def frame_v2(msg_id, payload, seq=0):
    payload = payload.rstrip(b"\0") or b"\0"
    hdr = struct.pack("<BBBBBB", len(payload), 0, 0, seq, 255, 190) + struct.pack("<I", msg_id)[:3]
    crc = x25(hdr + payload + bytes([CRC_EXTRA[msg_id]]))
    return b"\xfd" + hdr + payload + struct.pack("<H", crc)


heartbeat = struct.pack("<IBBBBB", 0, 6, 8, 0, 4, 3)
stream = frame_v2(0, heartbeat) + frame_v2(76, command_long(400, 1.0), 1)
write("mavlink_frames", sel(76) + stream)
write("mavlink_frames", sel(23) + frame_v2(23, payloads[13][1], 2) + frame_v2(0, heartbeat, 3))

# --- config: the shipped file and small edits of it.
with open(os.path.join(ROOT, "..", "config", "xrhex.toml"), "rb") as f:
    shipped = f.read()
write("config_toml", shipped)
for snippet in [
    "",
    '[http]\nlisten = "0.0.0.0:8080"\ntoken = "a-long-token"\nmax_connections = 8\n',
    '[sim]\nterrain = "slope:19:0"\nseed = 7\n',
    '[can]\ninterface = "socketcand://127.0.0.1:29536/can0"\n',
    '[[legs]]\nnode_id = 0\ndirection = 1\n',
    "[control]\nrate_hz = 100\n[mavlink]\npeers = [\"10.0.0.2:14550\"]\n",
]:
    write("config_toml", snippet)

# --- HTTP bodies: selector (0 behavior, 1 arm, 2 walk, 3 calibrate, 4 params, 5 sim fault).
bodies = [
    (0, '{"behavior":"stand"}'),
    (0, '{"behavior":"reactive_walk"}'),
    (1, '{"armed":true}'),
    (1, '{"armed":false}'),
    (2, '{"speed":0.5,"turn":-0.25}'),
    (3, '{"angle_rad":0.0}'),
    (4, '{"RS_K_MEAN":0.5,"WALK_PERIOD":1.2}'),
    (5, '{"fault":"offline","leg":2,"offline":true}'),
    (5, '{"fault":"axis_error","leg":1,"bits":256}'),
    (5, '{"fault":"heat","leg":1,"delta_k":90}'),
    (5, '{"fault":"push","force_x_n":40,"force_y_n":0,"force_z_n":0,"duration_s":0.5}'),
    (5, '{"fault":"drop_frames","fraction":0.1}'),
    (5, '{"fault":"friction","mu":0.3}'),
    (5, '{"fault":"clear"}'),
]
for s, b in bodies:
    write("http_bodies", bytes([s]) + b.encode())
