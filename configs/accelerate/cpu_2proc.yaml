# Two processes on a machine without GPUs (gloo DDP on the CPU; what the tests run):
#   accelerate launch --config_file configs/accelerate/cpu_2proc.yaml -m laviplan.cli sft --config configs/laviplan/tiny_sft.yaml
# equivalent: accelerate launch --multi_gpu --num_processes 2 -m laviplan.cli sft --config ...
# Why not `--cpu --num_processes 2`: accelerate's CPU launcher starts ONE process unless it is
# given an MPI hostfile. The torchrun-style launcher below starts two, and laviplan runs them on
# the CPU (gloo) when torch sees no accelerator.
compute_environment: LOCAL_MACHINE
distributed_type: MULTI_GPU
num_machines: 1
num_processes: 2
mixed_precision: 'no'
dynamo_backend: 'NO'
