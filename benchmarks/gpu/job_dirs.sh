# Sourced by the GPU scripts that train jobs into $W/<job>/run (onboard_policies.sh, double_faults.sh).
# job_policies RUN: every learner's exported policy (RUN/members/m*/policy), or, for a population of
#   1 (no members/), RUN/policy; job_member POLICY: its learner's name (m<i>; RUN/policy is m0).
# pack_job W JOB OUT: the job's run dir without checkpoints and tb/, and without any file over 4 MiB
#   (what a page may cite is small; a returned file's limit is 16 MiB), as OUT/JOB.tgz.
job_policies() { local p; p=$(ls -d $1/members/m*/policy 2>/dev/null); echo "${p:-$1/policy}"; }
job_member() { local m; m=$(basename $(dirname $1)); [ $m = run ] && m=m0; echo $m; }
pack_job() {
  rm -rf $1/$2/run/checkpoints $1/$2/run/tb $1/$2/run/members/*/checkpoints
  find $1/$2 -type f -size +4M -delete
  tar czf $3/$2.tgz -C $1 $2
}
