# Lightning DDP, unchanged model code: trainer=ddp trainer.devices=2 (gloo on CPU).
defaults:
  - default

strategy: ddp
devices: 2
