/*
 * The batch simulator: many robots tracking one reference, split over POSIX
 * threads. Kept out of the core library so that the core uses no threads;
 * compiled with -DFTK_NO_THREADS every block runs on the calling thread.
 */
#if !defined(FTK_NO_THREADS) && !defined(_POSIX_C_SOURCE)
#define _POSIX_C_SOURCE 200809L
#endif

#include "ftk_robot.h"

#ifndef FTK_NO_THREADS
#include <pthread.h>
#endif

/*
 * Robots of a batch are simulated in lockstep groups: they share each sample's
 * reference, and the independent robots give the processor work to overlap
 * (one robot alone is a chain of dependent operations). Each robot's
 * arithmetic is exactly that of run() in ftk_sim.c.
 */
#define FTK_GROUP 4

static void run_group(const ftk_trajectory *traj, const ftk_sim_settings *sim, size_t n, ftk_robot *robots,
                      int count)
{
    const ftk_real dt = FTK_R(1.0) / sim->rate_hz;
    const ftk_real h = dt / (ftk_real)sim->substeps;
    ftk_reference_plan plan;
    ftk_real ref[6];
    size_t k;
    int j, active = count;
    ftk_sim_plan_reference(&plan, traj);
    for (k = 0; k <= n && active > 0; ++k) {
        const ftk_real t = (ftk_real)k * dt;
        const ftk_status status = plan_eval(&plan, t, ref);
        if (status != FTK_OK) {
            for (j = 0; j < count; ++j) {
                if (robots[j].status == FTK_OK) {
                    robots[j].status = status;
                }
            }
            return;
        }
        active = 0;
        for (j = 0; j < count; ++j) {
            if (robots[j].status == FTK_OK) {
                robot_sample(&robots[j], t, ref, h, sim->substeps, k == n, NULL);
                active += robots[j].status == FTK_OK;
            }
        }
    }
}

typedef struct ftk_batch_job {
    const ftk_trajectory *traj;
    const ftk_sim_settings *sim;
    size_t n_intervals;
    size_t begin;
    size_t end;
    const ftk_config *configs;
    const ftk_initial *initials;
    ftk_run_summary *summaries;
} ftk_batch_job;

static void run_block(const ftk_batch_job *job)
{
    ftk_robot robots[FTK_GROUP];
    size_t members[FTK_GROUP];
    size_t i = job->begin;
    int j, count;
    while (i < job->end) {
        /* gather up to FTK_GROUP valid robots; invalid ones are answered at once */
        count = 0;
        while (i < job->end && count < FTK_GROUP) {
            ftk_run_summary *out = &job->summaries[i];
            ftk_status status = ftk_config_check(&job->configs[i]);
            if (status == FTK_OK) {
                status = ftk_sim_check_initial(&job->initials[i]);
            }
            if (status == FTK_OK) {
                robot_init(&robots[count], &job->configs[i], &job->initials[i]);
                members[count++] = i;
            } else {
                ftk_sim_zero_initial(&out->final);
                out->max_error = 0;
                out->final_error = 0;
                out->status = status;
            }
            ++i;
        }
        run_group(job->traj, job->sim, job->n_intervals, robots, count);
        for (j = 0; j < count; ++j) {
            ftk_run_summary *out = &job->summaries[members[j]];
            robot_result(&robots[j], &out->final, &out->max_error, &out->final_error);
            out->status = robots[j].status;
        }
    }
}

#ifndef FTK_NO_THREADS
static void *run_block_thread(void *arg)
{
    run_block((const ftk_batch_job *)arg);
    return NULL;
}
#endif

ftk_status ftk_simulate_batch(const ftk_trajectory *traj, const ftk_sim_settings *sim, size_t n,
                              const ftk_config *configs, const ftk_initial *initials,
                              ftk_run_summary *summaries, int n_threads)
{
    ftk_batch_job jobs[FTK_MAX_THREADS];
    size_t n_intervals = 0, i, chunk;
    int j, workers, started = 0;
    ftk_status status;

    if (traj == NULL || sim == NULL || ((configs == NULL || initials == NULL || summaries == NULL) && n > 0)) {
        return FTK_ERR_NULL;
    }
    if (n_threads < 1 || n_threads > FTK_MAX_THREADS) {
        return FTK_ERR_RANGE;
    }
    status = ftk_trajectory_check(traj);
    if (status == FTK_OK) {
        status = ftk_sim_check_settings(sim, &n_intervals);
    }
    if (status != FTK_OK) {
        return status;
    }
    if (n == 0) {
        return FTK_OK;
    }
    workers = (size_t)n_threads < n ? n_threads : (int)n;
#ifdef FTK_NO_THREADS
    workers = 1;
#endif
    chunk = (n + (size_t)workers - 1) / (size_t)workers;
    for (j = 0; j < workers; ++j) {
        jobs[j].traj = traj;
        jobs[j].sim = sim;
        jobs[j].n_intervals = n_intervals;
        jobs[j].begin = (size_t)j * chunk < n ? (size_t)j * chunk : n;
        jobs[j].end = jobs[j].begin + chunk < n ? jobs[j].begin + chunk : n;
        jobs[j].configs = configs;
        jobs[j].initials = initials;
        jobs[j].summaries = summaries;
    }
#ifndef FTK_NO_THREADS
    {
        pthread_t threads[FTK_MAX_THREADS];
        int thread_failed = 0;
        /* Block 0 runs on the calling thread; the others on their own threads. */
        for (j = 1; j < workers; ++j) {
            if (pthread_create(&threads[j], NULL, run_block_thread, &jobs[j]) != 0) {
                thread_failed = 1;
                break;
            }
            started = j;
        }
        run_block(&jobs[0]);
        for (j = 1; j <= started; ++j) {
            pthread_join(threads[j], NULL);
        }
        if (thread_failed) {
            /* Mark the robots whose block never ran. */
            for (j = started + 1; j < workers; ++j) {
                for (i = jobs[j].begin; i < jobs[j].end; ++i) {
                    ftk_sim_zero_initial(&summaries[i].final);
                    summaries[i].max_error = 0;
                    summaries[i].final_error = 0;
                    summaries[i].status = FTK_ERR_THREAD;
                }
            }
            return FTK_ERR_THREAD;
        }
    }
#else
    (void)started;
    run_block(&jobs[0]);
    for (j = 1; j < workers; ++j) {
        run_block(&jobs[j]);
    }
#endif
    for (i = 0; i < n; ++i) {
        if (summaries[i].status != FTK_OK) {
            return summaries[i].status;
        }
    }
    return FTK_OK;
}
