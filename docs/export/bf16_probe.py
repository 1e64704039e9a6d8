"""Probe which op's bf16-autocast backward crashes: each case runs in its own process."""
import subprocess, sys

CASES = {
 "conv7_big_input": "m=nn.Conv2d(64,256,7,padding=3); x=torch.randn(4,64,20,20,requires_grad=True)",
 "conv7_small_input_5x8": "m=nn.Conv2d(64,256,7,padding=3); x=torch.randn(4,64,5,8,requires_grad=True)",
 "conv7_small_input_5x8_wide": "m=nn.Conv2d(192,1536,7,padding=3); x=torch.randn(4,192,5,8,requires_grad=True)",
 "conv7_512_4096_5x8": "m=nn.Conv2d(512,4096,7,padding=3); x=torch.randn(4,512,5,8,requires_grad=True)",
 "convT_up8": "m=nn.ConvTranspose2d(6,6,16,stride=8,padding=4,bias=False); x=torch.randn(4,6,18,32,requires_grad=True)",
 "convT_up2": "m=nn.ConvTranspose2d(6,6,4,stride=2,padding=1,bias=False); x=torch.randn(4,6,5,8,requires_grad=True)",
 "avgpool_ceil": "m=lambda t: F.avg_pool2d(t,32,32,ceil_mode=True,count_include_pad=False); x=torch.randn(4,1,144,256,requires_grad=True)",
 "maxpool_ceil": "m=nn.MaxPool2d(2,2,ceil_mode=True); x=torch.randn(4,64,9,16,requires_grad=True)",
 "bn_conv": "m=nn.Sequential(nn.Conv2d(64,256,7,padding=3),nn.BatchNorm2d(256)); x=torch.randn(4,64,5,8,requires_grad=True)",
}
PROLOGUE = """
import torch, torch.nn as nn, torch.nn.functional as F
torch.set_num_threads(1); torch.manual_seed(0)
"""
BODY = """
for _ in range(3):
    with torch.autocast("cpu", dtype=torch.bfloat16):
        y = m(x)
    y.float().sum().backward()
print("ok", y.dtype)
"""
for name, setup in CASES.items():
    if len(sys.argv) > 1 and name not in sys.argv[1:]:
        continue
    r = subprocess.run([sys.executable, "-c", PROLOGUE + setup + BODY], capture_output=True, text=True, timeout=300)
    print(f"{name}: rc={r.returncode} {r.stdout.strip()} {r.stderr.strip()[-200:]}", flush=True)
