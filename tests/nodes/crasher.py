"""A node that prints 30 numbered lines after half a second and dies with exit code 3."""

import sys
import time

time.sleep(0.5)
for i in range(1, 31):
    print(f'crasher line {i}', flush=True)
sys.exit(3)
