/* The threads that share one batch call's blocks (plants/kernels.py appends this file to every kernel's source,
   after rk4_block).

   The caller never waits for a worker to arrive. It publishes the call (a new generation of `ticket`), takes blocks
   itself until none is left, and then waits only for the blocks a worker took and has not finished. A worker the
   host holds up between blocks costs the call nothing. (OpenMP's parallel for, used before, ends with a barrier that
   every thread of the region must reach: on a machine whose other CPUs were busy, each 30-us step of the gimbal batch
   then waited for the host to give a worker a time slice, and two threads ran 5 to 20 times slower than one.)

   Workers spin for SPIN_NS after a call, so the next step of a batch finds them awake, then sleep on a condition
   variable. A second caller of the same library while a call runs (another Python thread) steps its batch alone;
   a forked child starts without workers and makes its own. */
#include <pthread.h>
#include <sched.h>
#include <stdatomic.h>
#include <time.h>

#define POOL_MAX 64       /* workers at most (threads - 1 of the call that asks for the most) */
#define SPIN_NS 200000L   /* how long an idle worker spins before it sleeps [ns] */

#if defined(__x86_64__) || defined(__i386__)
#define CPU_RELAX() __builtin_ia32_pause()
#elif defined(__aarch64__)
#define CPU_RELAX() __asm__ __volatile__("yield")
#else
#define CPU_RELAX() ((void)0)
#endif

/* one call: `steps` steps of blocks 0 .. blocks - 1 from step k0 (the first at time t, step k at k * step_s), each
   rk4_block's n RK4 steps of h, and how many threads may take the blocks */
typedef struct { long members, blocks, threads, n, u_stride, k0, steps; double t, step_s, h; const double *xin; double *xout;
                 const double *us; const double *pk; } pool_job;

static pool_job jobs[2];                 /* generation g's call is jobs[g & 1]: a late worker reads the older one */
static _Atomic unsigned long ticket;     /* generation << 32 | the next block not taken */
static _Atomic long worker_done;         /* blocks of this generation finished by workers */
static _Atomic int sleepers;             /* workers waiting on `wake` (changed under `sleep_lock`) */
static pthread_mutex_t sleep_lock = PTHREAD_MUTEX_INITIALIZER;
static pthread_cond_t wake = PTHREAD_COND_INITIALIZER;
static pthread_mutex_t caller_lock = PTHREAD_MUTEX_INITIALIZER;  /* one call at a time uses the workers */
static long workers;                     /* started so far (changed by the caller holding caller_lock) */
static int fork_handler;
/* On a busy machine workers can cost more than they give. One the host deschedules while it holds a block makes
   the caller wait for the host's next time slice for it (milliseconds, against a 1-ms step's tens of microseconds);
   one that spins where the host does not run it takes few blocks, and its spinning takes CPU time the caller could
   have had. So the caller measures: calls run in epochs of EPOCH_NS of call time, each epoch either shared with the
   workers or alone (the workers then go to sleep), and an epoch's cost is its time per block-step. The first epoch
   goes alone, the next one shared; then each epoch takes the way whose last epoch cost less, and every `explore`-th
   epoch the other way, to keep its cost current. An exploring epoch that loses doubles `explore` (up to
   EXPLORE_MAX); one that wins makes its way the chosen one and `explore` EXPLORE_MIN again. An epoch that has cost
   twice the other way's after a tenth of EPOCH_NS ends there. */
#define EPOCH_NS 10000000.0  /* call time an epoch's cost is measured over [ns] */
#define EXPLORE_MIN 4
#define EXPLORE_MAX 64
static double epoch_ns, epoch_work;  /* this epoch's call time [ns] and block-steps so far */
static double cost_ns[2];            /* the last epoch's ns per block-step: [0] alone, [1] shared; 0 = not measured */
static int shared = 0;               /* this epoch's way: alone first (sharing on a busy machine can cost milliseconds) */
static int sharing = -1;             /* pool_set_sharing: -1 measure (the above), 0 always alone, 1 always shared */
static long explore = EXPLORE_MIN, since_explored = 1;  /* epochs since the last exploring one; all these are
                                                         changed by the caller holding caller_lock */

/* the way of the next epoch, from the one just measured */
static void next_epoch(void) {
    cost_ns[shared] = epoch_ns / epoch_work;
    epoch_ns = epoch_work = 0.0;
    const int exploring = since_explored == 0;  /* this epoch went the other way */
    const int best = cost_ns[!shared] == 0.0 ? !shared : cost_ns[1] <= cost_ns[0];
    if (exploring)
        explore = best == shared ? EXPLORE_MIN : (explore < EXPLORE_MAX ? 2 * explore : EXPLORE_MAX);
    since_explored++;
    if (since_explored >= explore) {
        shared = !best;
        since_explored = 0;
    } else {
        shared = best;
    }
}

/* every step of one block: the block's rows of xout after the first step, in place */
static void run_job_block(const pool_job *job, long block) {
    for (long s = 0; s < job->steps; s++)
        rk4_block(block * W, job->members, s ? (double)(job->k0 + s) * job->step_s : job->t, job->h, job->n,
                  s ? job->xout : job->xin, job->xout, job->us, job->u_stride, job->pk);
}

/* block `i` of generation `gen` if it is still that generation's call and a block is left, else -1 */
static long take_block(unsigned long gen, long blocks) {
    unsigned long now = atomic_load_explicit(&ticket, memory_order_acquire);
    while ((now >> 32) == gen && (long)(now & 0xffffffffUL) < blocks)
        if (atomic_compare_exchange_weak_explicit(&ticket, &now, now + 1, memory_order_acq_rel, memory_order_acquire))
            return (long)(now & 0xffffffffUL);
    return -1;
}

static long elapsed_ns(const struct timespec *since) {
    struct timespec now;
    clock_gettime(CLOCK_MONOTONIC, &now);
    return (now.tv_sec - since->tv_sec) * 1000000000L + (now.tv_nsec - since->tv_nsec);
}

/* the generation after `seen`, spinning SPIN_NS and then sleeping until it is published */
static unsigned long next_generation(unsigned long seen) {
    struct timespec start;
    clock_gettime(CLOCK_MONOTONIC, &start);
    for (long spins = 0;; spins++) {
        unsigned long gen = atomic_load_explicit(&ticket, memory_order_acquire) >> 32;
        if (gen != seen)
            return gen;
        if ((spins & 63) == 63 && elapsed_ns(&start) > SPIN_NS)
            break;
        CPU_RELAX();
    }
    pthread_mutex_lock(&sleep_lock);
    atomic_fetch_add(&sleepers, 1);  /* before the check below: a caller that publishes after it sees a sleeper */
    unsigned long gen;
    while ((gen = atomic_load(&ticket) >> 32) == seen)
        pthread_cond_wait(&wake, &sleep_lock);
    atomic_fetch_sub(&sleepers, 1);
    pthread_mutex_unlock(&sleep_lock);
    return gen;
}

static void *pool_worker(void *arg) {
    const long id = (long)arg;  /* 1, 2, …: the caller is thread 0 */
    unsigned long seen = atomic_load(&ticket) >> 32;
    for (;;) {
        seen = next_generation(seen);
        const pool_job *job = &jobs[seen & 1];
        if (id >= job->threads)  /* read before the take: if the call has moved on, the take refuses */
            continue;
        long block;
        while ((block = take_block(seen, job->blocks)) >= 0) {
            run_job_block(job, block);
            atomic_fetch_add_explicit(&worker_done, 1, memory_order_release);
        }
    }
    return NULL;
}

static void pool_forget_workers(void) {  /* in a forked child: the parent's workers did not come along */
    workers = 0;
    atomic_store(&sleepers, 0);
    pthread_mutex_init(&sleep_lock, NULL);
    pthread_cond_init(&wake, NULL);
    pthread_mutex_init(&caller_lock, NULL);
}

/* start workers until `wanted` run (fewer if the system refuses a thread) */
static void pool_grow(long wanted) {
    if (!fork_handler)
        fork_handler = pthread_atfork(NULL, NULL, pool_forget_workers) == 0;
    while (workers < wanted && workers < POOL_MAX) {
        pthread_t thread;
        pthread_attr_t attr;
        pthread_attr_init(&attr);
        pthread_attr_setdetachstate(&attr, PTHREAD_CREATE_DETACHED);
        const int failed = pthread_create(&thread, &attr, pool_worker, (void *)(workers + 1));
        pthread_attr_destroy(&attr);
        if (failed)
            return;
        workers++;
    }
}

static void pool_share(const pool_job *job);

/* -1: choose by measured cost (the default); 0: the caller always steps alone; 1: it always shares */
void pool_set_sharing(int mode) {
    pthread_mutex_lock(&caller_lock);
    sharing = mode;
    pthread_mutex_unlock(&caller_lock);
}

/* every block of `job`, shared with up to job->threads - 1 workers when that has lately been faster */
static void pool_run(pool_job job) {
    if (job.threads <= 1 || job.blocks <= 1 || pthread_mutex_trylock(&caller_lock) != 0) {
        for (long b = 0; b < job.blocks; b++)
            run_job_block(&job, b);
        return;
    }
    struct timespec start;
    clock_gettime(CLOCK_MONOTONIC, &start);
    if (sharing >= 0 ? !sharing : !shared)
        for (long b = 0; b < job.blocks; b++)
            run_job_block(&job, b);
    else
        pool_share(&job);
    if (sharing >= 0) {
        pthread_mutex_unlock(&caller_lock);
        return;
    }
    epoch_ns += (double)elapsed_ns(&start);
    epoch_work += (double)job.blocks * (double)job.steps;
    const double other = cost_ns[!shared];
    if (epoch_ns >= EPOCH_NS || (epoch_ns >= EPOCH_NS / 10 && other > 0.0 && epoch_ns > 2.0 * other * epoch_work))
        next_epoch();  /* an epoch already twice as dear as the other way ends early: a lost cause */
    pthread_mutex_unlock(&caller_lock);
}

/* every block of `job`, taken by the caller and the workers */
static void pool_share(const pool_job *job) {
    pool_grow(job->threads - 1);
    const unsigned long gen = ((atomic_load_explicit(&ticket, memory_order_relaxed) >> 32) + 1) & 0xffffffffUL;
    jobs[gen & 1] = *job;
    atomic_store_explicit(&worker_done, 0, memory_order_relaxed);
    atomic_store(&ticket, gen << 32);  /* publishes jobs[gen & 1] and the reset count */
    if (atomic_load(&sleepers) > 0) {
        pthread_mutex_lock(&sleep_lock);
        pthread_cond_broadcast(&wake);
        pthread_mutex_unlock(&sleep_lock);
    }
    long mine = 0, block;
    while ((block = take_block(gen, job->blocks)) >= 0) {
        run_job_block(job, block);
        mine++;
    }
    for (long spins = 0; atomic_load_explicit(&worker_done, memory_order_acquire) < job->blocks - mine; spins++)
        if ((spins & 1023) == 1023)
            sched_yield();  /* a worker holds a block: on a CPU we share with it, let it finish */
        else
            CPU_RELAX();
}
