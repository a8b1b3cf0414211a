# 8 GPUs, DeepSpeed ZeRO-2 (needs `pip install deepspeed`):
# accelerate launch --config_file configs/accelerate/deepspeed_zero2.yaml -m laviplan.cli sft --config ...
compute_environment: LOCAL_MACHINE
distributed_type: DEEPSPEED
deepspeed_config:
  zero_stage: 2
  offload_optimizer_device: none
  offload_param_device: none
  gradient_clipping: 1.0
  zero3_init_flag: false
num_machines: 1
num_processes: 8
mixed_precision: bf16
