# Writes opencv_reference.txt: the boxes OpenCV's CascadeClassifier finds on the photographs
# scikit-image ships, the reference of the face-detector tests.
#
#   python3 -m venv /tmp/cv && /tmp/cv/bin/pip install opencv-python-headless==4.12.0.88 \
#       scikit-image==0.26.0 pillow
#   /tmp/cv/bin/python components/tests/vision/opencv_reference.py > components/tests/vision/opencv_reference.txt
#
# Images are decoded with Pillow (alpha dropped), colour converted with cv2.COLOR_RGB2GRAY,
# then detectMultiScale(grey, scaleFactor=1.1, minNeighbors=0 | 3) with the cascades of
# Debian's opencv-data (byte-identical to those in opencv-python-headless 4.12.0.88).
import os, sys
import cv2, numpy as np, skimage
from PIL import Image

HAAR = "/usr/share/opencv4/haarcascades"
DATA = os.path.join(os.path.dirname(skimage.__file__), "data")
CASCADES = {
    "default": "haarcascade_frontalface_default.xml",
    "alt": "haarcascade_frontalface_alt.xml",
    "alt2": "haarcascade_frontalface_alt2.xml",
}
# The tree cascades are checked on a few photographs; the default one on all of them.
TREE_IMAGES = {"astronaut.png", "camera.png", "coins.png", "chelsea.png"}

print(f"# OpenCV {cv2.__version__}, scikit-image {skimage.__version__}: "
      "image cascade kind [x y w h [numDetections]]")
print("# 'listed' marks an image that was run; 'raw' lines are the candidates of minNeighbors 0 "
      "(sorted), 'mn3' lines the boxes of minNeighbors 3 with their numDetections.")
for name in sorted(os.listdir(DATA)):
    if not name.endswith((".png", ".jpg")):
        continue
    a = np.asarray(Image.open(os.path.join(DATA, name)))
    if a.dtype == bool:
        a = a.astype(np.uint8) * 255
    if a.dtype != np.uint8:
        print(f"# {name}: skipped, {a.dtype}")
        continue
    g = cv2.cvtColor(np.ascontiguousarray(a[..., :3]), cv2.COLOR_RGB2GRAY) if a.ndim == 3 else a
    for key, file in CASCADES.items():
        if key != "default" and name not in TREE_IMAGES:
            continue
        cc = cv2.CascadeClassifier(os.path.join(HAAR, file))
        assert not cc.empty(), file
        print(name, key, "listed")
        raw = np.asarray(cc.detectMultiScale(g, 1.1, 0)).reshape(-1, 4).tolist()
        for r in sorted(map(tuple, raw)):
            print(name, key, "raw", *r)
        boxes, nd = cc.detectMultiScale2(g, 1.1, 3)
        for r, n in zip(np.asarray(boxes).reshape(-1, 4).tolist(), list(nd)):
            print(name, key, "mn3", *r, int(n))
