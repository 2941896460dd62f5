# The OpenCV side of the face_detect example's timing: the same 640x480 frame (the photograph
# centred on grey and cropped), cvtColor + detectMultiScale(gray, 1.1, 3) per frame, one thread.
#
#   pip install opencv-python-headless==4.12.0.88 scikit-image==0.26.0 pillow
#   python components/examples/face_detect_opencv.py PHOTO [FRAMES]
#
# Run it interleaved with `cargo run --release -p opros-components --example face_detect`.
import sys, time
import cv2, numpy as np
from PIL import Image

W, H = 640, 480
cv2.setNumThreads(1)
photo = np.asarray(Image.open(sys.argv[1]))
frames = int(sys.argv[2]) if len(sys.argv) > 2 else 20
if photo.ndim == 2:
    photo = np.stack([photo] * 3, axis=-1)
photo = photo[..., :3]
ph, pw = photo.shape[:2]
cw, ch = min(pw, W), min(ph, H)
sx, sy, dx, dy = (pw - cw) // 2, (ph - ch) // 2, (W - cw) // 2, (H - ch) // 2
frame = np.full((H, W, 3), 128, np.uint8)
frame[dy:dy + ch, dx:dx + cw] = photo[sy:sy + ch, sx:sx + cw]
cc = cv2.CascadeClassifier("/usr/share/opencv4/haarcascades/haarcascade_frontalface_default.xml")
boxes, n = cc.detectMultiScale2(cv2.cvtColor(frame, cv2.COLOR_RGB2GRAY), 1.1, 3)
print("OpenCV", cv2.__version__, "faces", np.asarray(boxes).tolist(), "detections", [int(k) for k in n])
wall, cpu = [], []
for _ in range(frames):
    t0, c0 = time.perf_counter(), time.thread_time()
    cc.detectMultiScale(cv2.cvtColor(frame, cv2.COLOR_RGB2GRAY), 1.1, 3)
    wall.append((time.perf_counter() - t0) * 1e3)
    cpu.append((time.thread_time() - c0) * 1e3)
print("median wall %.2f ms  p10 %.2f  p90 %.2f  thread CPU median %.2f ms" % (
    np.median(wall), np.percentile(wall, 10), np.percentile(wall, 90), np.median(cpu)))
