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
/* On a busy machine workers cost more than they give. One the host deschedules while it holds a block makes the
   caller wait for the host's next time slice for it (milliseconds, against a 1-ms step's tens of microseconds); one
   that spins where the host does not run it takes few blocks, and its spinning takes CPU time the caller could have
   had. After a call that waited for workers longer than it worked itself (and over STALL_NS), or whose awake workers
   took under half their share of its blocks, the caller makes the next `backoff` calls alone (the workers go to
   sleep), and `backoff` doubles up to BACKOFF_MAX; BACKOFF_MAX calls in a row without one halve it again. */
#define BACKOFF_MIN 16
#define BACKOFF_MAX 4096
#define STALL_NS 10000L  /* a wait shorter than this is no stall, whatever the call's own work [ns] */
static long backoff = BACKOFF_MIN, solo_calls, good_calls;  /* changed by the caller holding caller_lock */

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

/* start workers until `wanted` run (fewer if the system refuses a thread); whether it started any */
static int pool_grow(long wanted) {
    const long before = workers;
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
            break;
        workers++;
    }
    return workers > before;
}

/* every block of `job`, shared with up to job->threads - 1 workers */
static void pool_run(pool_job job) {
    if (job.threads <= 1 || job.blocks <= 1 || pthread_mutex_trylock(&caller_lock) != 0) {
        for (long b = 0; b < job.blocks; b++)
            run_job_block(&job, b);
        return;
    }
    if (solo_calls > 0) {
        solo_calls--;
        pthread_mutex_unlock(&caller_lock);
        for (long b = 0; b < job.blocks; b++)
            run_job_block(&job, b);
        return;
    }
    const int started = pool_grow(job.threads - 1);
    const unsigned long gen = ((atomic_load_explicit(&ticket, memory_order_relaxed) >> 32) + 1) & 0xffffffffUL;
    jobs[gen & 1] = job;
    atomic_store_explicit(&worker_done, 0, memory_order_relaxed);
    atomic_store(&ticket, gen << 32);  /* publishes jobs[gen & 1] and the reset count */
    const int asleep = atomic_load(&sleepers) > 0;
    if (asleep) {
        pthread_mutex_lock(&sleep_lock);
        pthread_cond_broadcast(&wake);
        pthread_mutex_unlock(&sleep_lock);
    }
    struct timespec start;
    clock_gettime(CLOCK_MONOTONIC, &start);
    long mine = 0, block;
    while ((block = take_block(gen, job.blocks)) >= 0) {
        run_job_block(&job, block);
        mine++;
    }
    const long own_ns = elapsed_ns(&start);
    for (long spins = 0; atomic_load_explicit(&worker_done, memory_order_acquire) < job.blocks - mine; spins++)
        if ((spins & 1023) == 1023)
            sched_yield();  /* a worker holds a block: on a CPU we share with it, let it finish */
        else
            CPU_RELAX();
    const long waited_ns = elapsed_ns(&start) - own_ns;
    const int held_up = waited_ns > own_ns && waited_ns > STALL_NS;  /* waited longer than it worked: a worker held up mid-block */
    /* the workers took under half their share, though none had to be woken or started (a worker that spins where the
       host does not run it: on a busy machine, its spinning takes the CPU from the caller) */
    const int idle = !asleep && !started && 2 * job.threads * (job.blocks - mine) < job.blocks;
    if (held_up || idle) {
        solo_calls = backoff;
        backoff = backoff < BACKOFF_MAX ? 2 * backoff : BACKOFF_MAX;
        good_calls = 0;
    } else if (backoff > BACKOFF_MIN && ++good_calls >= BACKOFF_MAX) {
        backoff /= 2;
        good_calls = 0;
    }
    pthread_mutex_unlock(&caller_lock);
}
