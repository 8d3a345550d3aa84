"""Cross-check of `curbfuse import --bag` against a peer writer (mcap-ros2-support).

write OUT.mcap EXPECTED.json: writes a small ROS 2 bag (sensor_msgs Image rgb8 / bgr8 / mono8,
CompressedImage PNG on its own topic, the LeddarSDK driver's PointCloud2, a 16-range LaserScan) and what every
frame must become.
compare EXPECTED.json DATASET camera|compressed cloud|scan: compares the imported dataset with it, frame by
frame (time, label, pixels, distances). Exits 1 on any difference.
"""
import csv
import json
import math
import struct
import sys
import zlib

HEADER = """================================================================================
MSG: std_msgs/Header
builtin_interfaces/Time stamp
string frame_id
================================================================================
MSG: builtin_interfaces/Time
int32 sec
uint32 nanosec"""
IMAGE = "std_msgs/Header header\nuint32 height\nuint32 width\nstring encoding\nuint8 is_bigendian\nuint32 step\nuint8[] data\n" + HEADER
COMPRESSED = "std_msgs/Header header\nstring format\nuint8[] data\n" + HEADER
CLOUD = """std_msgs/Header header
uint32 height
uint32 width
PointField[] fields
bool is_bigendian
uint32 point_step
uint32 row_step
uint8[] data
bool is_dense
================================================================================
MSG: sensor_msgs/PointField
string name
uint32 offset
uint8 datatype
uint32 count
""" + HEADER
SCAN = """std_msgs/Header header
float32 angle_min
float32 angle_max
float32 angle_increment
float32 time_increment
float32 scan_time
float32 range_min
float32 range_max
float32[] ranges
float32[] intensities
""" + HEADER

T0 = 1_700_000_000  # seconds
W, H = 6, 4


def png_gray(w, h, px):
    raw = b"".join(b"\x00" + bytes(px[y * w:(y + 1) * w]) for y in range(h))

    def chunk(t, d):
        return struct.pack(">I", len(d)) + t + d + struct.pack(">I", zlib.crc32(t + d) & 0xFFFFFFFF)

    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 0, 0, 0, 0))
            + chunk(b"IDAT", zlib.compress(raw)) + chunk(b"IEND", b""))


def read_png(path):
    """Decode an 8-bit gray, gray+alpha, RGB or RGBA PNG (any filter) to RGB triples."""
    data = open(path, "rb").read()
    pos, idat = 8, b""
    while pos < len(data):
        n, t = struct.unpack(">I4s", data[pos:pos + 8])
        body = data[pos + 8:pos + 8 + n]
        if t == b"IHDR":
            w, h, depth, color = struct.unpack(">IIBB", body[:10])
        elif t == b"IDAT":
            idat += body
        pos += 12 + n
    assert depth == 8, depth
    bpp = {0: 1, 4: 2, 2: 3, 6: 4}[color]
    raw, stride, prev, rows, i = zlib.decompress(idat), w * bpp, bytearray(w * bpp), [], 0
    for _ in range(h):
        f, line = raw[i], bytearray(raw[i + 1:i + 1 + stride])
        i += 1 + stride
        for x in range(stride):
            a = line[x - bpp] if x >= bpp else 0
            b, c = prev[x], prev[x - bpp] if x >= bpp else 0
            if f == 1:
                line[x] = (line[x] + a) & 255
            elif f == 2:
                line[x] = (line[x] + b) & 255
            elif f == 3:
                line[x] = (line[x] + (a + b) // 2) & 255
            elif f == 4:
                p = a + b - c
                pa, pb, pc = abs(p - a), abs(p - b), abs(p - c)
                line[x] = (line[x] + (a if pa <= pb and pa <= pc else b if pb <= pc else c)) & 255
        rows.append(line)
        prev = line
    out = []
    for line in rows:
        for x in range(w):
            p = line[x * bpp:(x + 1) * bpp]
            out.append((p[0],) * 3 if bpp <= 2 else tuple(p[:3]))
    return out


def write(path, expected_path):
    from mcap_ros2.writer import Writer

    expected = {"camera": [], "compressed": [], "cloud": [], "scan": []}
    with open(path, "wb") as f:
        w = Writer(f)
        s_img = w.register_msgdef("sensor_msgs/msg/Image", IMAGE)
        s_cmp = w.register_msgdef("sensor_msgs/msg/CompressedImage", COMPRESSED)
        s_cloud = w.register_msgdef("sensor_msgs/msg/PointCloud2", CLOUD)
        s_scan = w.register_msgdef("sensor_msgs/msg/LaserScan", SCAN)
        for k in range(16):
            sec, nsec = T0 + k // 10, (k % 10) * 100_000_000 + 123_456
            ns = sec * 10**9 + nsec
            hdr = {"stamp": {"sec": sec, "nanosec": nsec}, "frame_id": "cam"}
            t_ms = sec * 1000 + nsec // 1_000_000
            label = "negative" if k % 8 < 4 else "positive"
            rgb = [((x * 40 + k * 7) % 256, (y * 60 + k) % 256, (x * y * 9 + 3 * k) % 256) for y in range(H) for x in range(W)]
            kind = ["rgb8", "bgr8", "mono8"][k % 3]
            if kind == "rgb8":
                data = bytes(v for p in rgb for v in p)
            elif kind == "bgr8":
                data = bytes(v for p in rgb for v in p[::-1])
            else:
                rgb = [(p[0],) * 3 for p in rgb]
                data = bytes(p[0] for p in rgb)
            step = W if kind == "mono8" else W * 3
            w.write_message("/camera", s_img, {"header": hdr, "height": H, "width": W, "encoding": kind, "is_bigendian": 0, "step": step, "data": data}, ns, ns)
            gray = [(x * 31 + y * 17 + k * 5) % 256 for y in range(H) for x in range(W)]
            w.write_message("/camera/compressed", s_cmp, {"header": hdr, "format": "png", "data": png_gray(W, H, gray)}, ns, ns)
            expected["compressed"].append({"t_ms": t_ms, "label": label, "rgb": [(g, g, g) for g in gray]})
            expected["camera"].append({"t_ms": t_ms, "label": label, "rgb": rgb})
            # Leddar, 5 ms after the camera: one echo cloud and one scan per camera frame.
            lns = ns + 5_000_000
            lhdr = {"stamp": {"sec": lns // 10**9, "nanosec": lns % 10**9}, "frame_id": "leddar"}
            lt = lns // 1_000_000
            echoes, nearest = [], [None] * 16
            for ch in range(16):
                if (ch + k) % 7 == 0:
                    continue  # no echo
                d = round(1.0 + 0.125 * ch + 0.03125 * k, 5)
                echoes.append((ch, d, 100.0 + ch, 1))
                echoes.append((ch, d + 3.0, 20.0, 1))  # a farther echo
                if ch % 4 == 1:
                    echoes.append((ch, 0.25, 500.0, 0))  # a nearer invalid echo
                nearest[ch] = struct.unpack("<f", struct.pack("<f", d))[0]
            pts = b"".join(struct.pack("<IffH2x", c, d, a, fl) for c, d, a, fl in echoes)
            fields = [{"name": n, "offset": o, "datatype": t, "count": 1} for n, o, t in
                      [("indices", 0, 6), ("distances", 4, 7), ("amplitudes", 8, 7), ("flags", 12, 4)]]
            w.write_message("/leddar/scan_raw", s_cloud, {"header": lhdr, "height": 1, "width": len(echoes), "fields": fields, "is_bigendian": False,
                                                        "point_step": 16, "row_step": 16 * len(echoes), "data": pts, "is_dense": True}, lns, lns)
            ranges = [r if r is not None else (float("inf") if ch % 2 else 0.0) for ch, r in enumerate(nearest)]
            w.write_message("/leddar/scan", s_scan, {"header": lhdr, "angle_min": -0.4, "angle_max": 0.4, "angle_increment": 0.05, "time_increment": 0.0,
                                                   "scan_time": 0.02, "range_min": 0.1, "range_max": 50.0, "ranges": ranges, "intensities": []}, lns, lns)
            expected["cloud"].append({"t_ms": lt, "label": label, "d": nearest})
            expected["scan"].append({"t_ms": lt, "label": label, "d": nearest})
        w.finish()
    json.dump(expected, open(expected_path, "w"))


def compare(expected_path, dataset, camera_kind, leddar_kind):
    exp = json.load(open(expected_path))
    exp["camera"] = exp[camera_kind]
    cam = list(csv.DictReader(open(f"{dataset}/camera.csv")))
    led = list(csv.DictReader(open(f"{dataset}/leddar.csv")))
    bad = 0
    if len(cam) != len(exp["camera"]) or len(led) != len(exp[leddar_kind]):
        print(f"frame counts differ: camera {len(cam)} vs {len(exp['camera'])}, leddar {len(led)} vs {len(exp[leddar_kind])}")
        return 1
    for row, e in zip(cam, exp["camera"]):
        got = read_png(f"{dataset}/{row['path']}")
        if int(row["timestamp_ms"]) != e["t_ms"] or row["label"] != e["label"] or got != [tuple(p) for p in e["rgb"]]:
            print(f"camera frame {e['t_ms']} differs: {row}")
            bad += 1
    for row, e in zip(led, exp[leddar_kind]):
        d = [float(row[f"d{i + 1:02}"]) if row[f"d{i + 1:02}"] else None for i in range(16)]
        if int(row["timestamp_ms"]) != e["t_ms"] or row["label"] != e["label"] or d != e["d"]:
            print(f"leddar frame {e['t_ms']} differs: {d} vs {e['d']}")
            bad += 1
    print(f"{camera_kind} + {leddar_kind}: {len(cam)} camera + {len(led)} Leddar frames compared, {bad} differ")
    return 1 if bad else 0


if __name__ == "__main__":
    if sys.argv[1] == "write":
        write(sys.argv[2], sys.argv[3])
    else:
        sys.exit(compare(sys.argv[2], sys.argv[3], sys.argv[4], sys.argv[5]))
